// What `carpus inspect`, `carpus tessellate` and `carpus demo` compute from a manifold surface:
// the JSON summary of its structure and measured smoothness, and the tessellation mesh with
// curvature scalars.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "carpus/surface/manifold_surface.h"
#include "carpus/surface/mesh.h"

namespace carpus::cli {

struct InspectOptions {
  int partitionSamples = 20000;  ///< random surface points for partition_of_unity_max_error
  int samplesPerEdge = 7;        ///< points per interior edge for continuity_jumps
  int bboxResolution = 8;        ///< grid cells per quad side for the bounding box of the surface
};

/// The `carpus inspect` object (fields documented in docs/cli.md).
nlohmann::json inspectSurface(const ManifoldSurface& S, const InspectOptions& options = {});

/// The structure fields shared by `carpus surface` and `carpus inspect`: quads, charts,
/// control_points, generator_vertices, generator_faces, genus, boundary_loops, levels, k, degree, grid.
nlohmann::json structureSummary(const ManifoldSurface& S);

/// The tessellation of S at `resolution` (tessellation.h), with per-vertex normals and, when
/// `withCurvature`, the scalars "mean_curvature" and "gaussian_curvature" (1/mm, 1/mm^2) from
/// ManifoldSurface::geometry at every vertex's surface point.
PolygonMesh tessellationMesh(const ManifoldSurface& S, int resolution, bool withCurvature);

/// True when the mesh format of `path` (by extension) stores per-vertex scalars (.ply, .vtk).
bool formatHasScalars(const std::string& path);
/// Throws UsageError unless `path` ends in .ply, .obj, .stl or .vtk (case-insensitive).
void checkMeshOutputFormat(const std::string& path);

}  // namespace carpus::cli
