// TriangleMeshQuery: exact closest points, signed distances and ray hits on a plain triangle mesh
// (a bone the user has as a mesh, without a fitted surface). Embree (float) culls the triangles;
// the answer is computed in double on the mesh's own triangles. Signed distances use the
// angle-weighted pseudo-normal of the closest feature (face, edge or vertex; Baerentzen & Aanaes
// 2005), which gives the correct sign for any point near a closed, consistently oriented mesh.
// Built once, then const: queries are thread-safe.
#pragma once

#include <Eigen/Core>
#include <limits>
#include <memory>
#include <optional>
#include <string>

#include "carpus/surface/mesh.h"

namespace carpus {

/// Closest point of a triangle mesh to a query point.
struct MeshPoint {
  int triangle = -1;                                    ///< index into triangles()
  Eigen::Vector3d barycentric = Eigen::Vector3d::Zero();///< of the triangle's three corners
  Eigen::Vector3d position = Eigen::Vector3d::Zero();   ///< the closest point, mm
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();    ///< unit pseudo-normal of the closest feature
  double distance = 0;         ///< |x - position|, mm
  double signedDistance = 0;   ///< negative on the inner side (closed meshes; see isClosed())
};

/// A ray hit on the mesh: point = origin + t * unit(direction).
struct MeshRayHit {
  int triangle = -1;
  double t = 0;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();  ///< unit face normal
};

class TriangleMeshQuery {
 public:
  /// Polygons are fan-triangulated. Throws InvalidInput (naming `name`, the face or vertex) for an
  /// empty mesh, out-of-range indices, non-finite coordinates or a mesh whose triangles all have zero
  /// area. Degenerate triangles are kept but never win over a proper one at the same distance.
  explicit TriangleMeshQuery(const PolygonMesh& mesh, const std::string& name = "mesh");
  ~TriangleMeshQuery();
  TriangleMeshQuery(TriangleMeshQuery&&) noexcept;
  TriangleMeshQuery& operator=(TriangleMeshQuery&&) noexcept;
  TriangleMeshQuery(const TriangleMeshQuery&) = delete;
  TriangleMeshQuery& operator=(const TriangleMeshQuery&) = delete;

  const Eigen::MatrixX3d& vertices() const;
  const Eigen::MatrixX3i& triangles() const;
  /// Unit angle-weighted vertex normals (outward for an outward-oriented mesh).
  const Eigen::MatrixX3d& vertexNormals() const;
  /// Every edge has exactly two triangles, traversed in opposite directions (signed distances valid).
  bool isClosed() const;
  /// Total area, mm^2.
  double area() const;

  /// The closest point when some triangle lies within maxDistance of x (infinity: always);
  /// std::nullopt otherwise. Throws InvalidInput for non-finite x.
  std::optional<MeshPoint> closestPoint(const Eigen::Vector3d& x,
                                        double maxDistance = std::numeric_limits<double>::infinity()) const;
  /// True when some triangle lies within maxDistance of x (stops at the first one found: much
  /// cheaper than closestPoint for culling). Throws InvalidInput for non-finite x.
  bool anyWithin(const Eigen::Vector3d& x, double maxDistance) const;
  /// First hit of origin + t * unit(direction), t in [tMin, tMax]; std::nullopt when none.
  std::optional<MeshRayHit> intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction,
                                      double tMin = 0, double tMax = 1e30) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace carpus
