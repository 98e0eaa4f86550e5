// Plain polygon and triangle meshes as carpus exchanges them with files: vertex positions in mm,
// faces as vertex index lists (counter-clockwise seen from outside), optional per-vertex data.
// No topology checks here: PolyhedronTopology (polyhedron.h) validates a mesh when one is needed.
#pragma once

#include <Eigen/Core>
#include <string>
#include <utility>
#include <vector>

namespace carpus {

/// A named per-vertex scalar array (e.g. "distance_mm", "curvature_mean").
struct VertexScalar {
  std::string name;
  Eigen::VectorXd values;  ///< one value per vertex
};

/// Polygon mesh: vertices (#V x 3, mm) and faces (each >= 3 vertex indices, 0-based).
struct PolygonMesh {
  Eigen::MatrixX3d vertices;
  std::vector<std::vector<int>> faces;
  Eigen::MatrixX3d normals;             ///< optional: #V x 3 unit normals, or 0 rows
  std::vector<VertexScalar> scalars;    ///< optional per-vertex scalar arrays

  int nVertices() const { return static_cast<int>(vertices.rows()); }
  int nFaces() const { return static_cast<int>(faces.size()); }
};

}  // namespace carpus
