// Reading and writing polygon meshes in the common surface-mesh file formats, with carpus's own
// parsers (no third-party I/O library). Every problem with a file throws carpus::InvalidInput whose
// message starts with the file path, then "line N" (text formats) or "byte N" (binary data), then
// what is wrong. See docs/formats.md for the exact subset of each format.
#pragma once

#include <string>
#include <string_view>

#include "carpus/surface/mesh.h"

namespace carpus {

struct MeshReadOptions {
  /// Multiplies every coordinate (not normals, not scalars), e.g. 1000 for a file in metres -> mm.
  double unitScale = 1.0;
  /// Also read per-vertex data when the format has it: PLY nx/ny/nz and other float/double vertex
  /// properties, VTK POINT_DATA NORMALS and 1-component SCALARS, OBJ vn (when each vertex has one).
  bool readVertexData = true;
};

/// Reads a mesh; the format comes from the extension (case-insensitive):
/// .obj .off .ply .stl .vtk .iv .wrl. Faces keep the file's vertex order; nothing is triangulated
/// except VTK TRIANGLE_STRIPS. Throws InvalidInput (message "<path>: ...") for any problem.
PolygonMesh readMesh(const std::string& path, const MeshReadOptions& options = {});

/// Parses mesh file content held in memory. `name` picks the format by its extension and starts
/// every error message (normally the file path).
PolygonMesh parseMesh(std::string_view content, const std::string& name,
                      const MeshReadOptions& options = {});

/// True when `path` has an extension readMesh() understands.
bool isMeshFileExtension(const std::string& path);

/// Indices (ascending) of the vertices on a boundary edge of `mesh` (an edge of exactly one face),
/// e.g. a bone surface cut at a scan's field of view. Empty for a closed mesh or one without faces.
std::vector<int> boundaryVertexIndices(const PolygonMesh& mesh);

enum class PlyEncoding { Binary, Ascii };

struct MeshWriteOptions {
  PlyEncoding ply = PlyEncoding::Binary;  ///< binary = binary_little_endian 1.0
  bool vtkBinary = false;                 ///< VTK legacy BINARY (big-endian) instead of ASCII
};

/// Writes a mesh; format from the extension (case-insensitive): .ply .obj .stl .vtk.
///  - PLY: double x y z, double nx ny nz if normals, one `property double <name>` per VertexScalar;
///    faces as `list uchar int vertex_indices` (int count when a face has > 255 vertices).
///  - OBJ: v (and vn + f a//a when normals), full double precision.
///  - STL: binary, float32, polygons fan-triangulated, facet normals computed.
///  - VTK: legacy 4.2 POLYDATA, POINTS double, POLYGONS, POINT_DATA SCALARS/NORMALS.
/// The mesh is validated first (indices in range, faces >= 3 vertices, finite coordinates and
/// normals, every array #V long); the file is written atomically (temporary file, then rename), so
/// on any error no file (or the previous one) is left at `path`. Throws InvalidInput naming `path`.
void writeMesh(const std::string& path, const PolygonMesh& mesh, const MeshWriteOptions& options = {});

/// Checks what writeMesh() requires; throws InvalidInput "<name>: invalid mesh: ..." if violated.
void validateMesh(const PolygonMesh& mesh, const std::string& name);

}  // namespace carpus
