// Reading and writing point clouds: plain text (.xyz .csv .pts .txt) or the vertices of any mesh
// file readMesh() understands. Errors throw InvalidInput "<path>: line N: ...".
#pragma once

#include <Eigen/Core>
#include <string>
#include <string_view>

#include "carpus/surface/mesh_io.h"

namespace carpus {

/// Points (#P x 3) and optional normals (#P x 3, or 0 rows when the file has none).
struct PointCloud {
  Eigen::MatrixX3d points;
  Eigen::MatrixX3d normals;
};

/// Text point clouds: one point per line, 3 columns (x y z) or 6 (x y z nx ny nz), separated by
/// spaces, tabs or commas (or semicolons); `#` starts a comment; blank lines are skipped; an
/// optional non-numeric header line (e.g. "x,y,z") and, for .pts, an optional first line with the
/// point count are accepted. Every data line must have the same number of columns.
/// A mesh file (.obj .off .ply .stl .vtk .iv .wrl) gives its vertices (and normals if it has them).
/// options.unitScale multiplies the points (not the normals).
PointCloud readPointCloudWithNormals(const std::string& path, const MeshReadOptions& options = {});

/// The points of readPointCloudWithNormals().
Eigen::MatrixX3d readPointCloud(const std::string& path, const MeshReadOptions& options = {});

/// Parses text point cloud content held in memory; `name` starts the error messages.
PointCloud parsePointCloudText(std::string_view content, const std::string& name,
                               const MeshReadOptions& options = {});

/// Writes points as text, one "x y z" line each with round-trip precision: .xyz and .txt space-
/// separated, .csv comma-separated with an "x,y,z" header. Atomic; non-finite values are rejected.
void writePointCloud(const std::string& path, const Eigen::MatrixX3d& points);

/// As above with normals ("x y z nx ny nz"); `cloud.normals` has 0 rows or as many as the points.
void writePointCloud(const std::string& path, const PointCloud& cloud);

}  // namespace carpus
