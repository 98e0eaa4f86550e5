// A bone of a joint-space analysis: a fitted smooth surface (exact answers on the manifold surface)
// or a plain triangle mesh (exact answers on its triangles), with its sample points, built once and
// then shared and queried from many threads. Every query works in the bone's own (reference scan)
// frame; poses are applied by the caller in double (joint_space.h), so one index serves every pose.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "carpus/surface/closest_point.h"
#include "carpus/surface/manifold_surface.h"
#include "carpus/surface/mesh.h"

namespace carpus::analysis {

struct BoneOptions {
  /// Smooth bones: sample points are the vertices of a tessellation with this many cells per quad
  /// side (2 r^2 triangles per quad). Mesh bones are sampled at their own vertices.
  int resolution = 8;
  /// Tessellation cells per quad side of the closest-point index of smooth bones.
  int indexResolution = 4;
};

/// Closest point of a bone to a query point (bone frame).
struct BoneFoot {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();  ///< unit outward normal (mesh: feature pseudo-normal)
  double distance = 0;
  double signedDistance = 0;  ///< negative inside the bone
  SurfacePoint site;          ///< smooth bones: (quad, s, t) of the foot
  int triangle = -1;          ///< mesh bones: the triangle of the foot
};

class Bone {
 public:
  /// A smooth bone. Throws InvalidInput for a bad resolution (the message names the bone).
  static Bone fromSurface(const std::string& name, const ManifoldSurface& surface, const BoneOptions& options = {});
  /// A mesh bone (polygons are fan-triangulated). Throws InvalidInput for an empty or broken mesh.
  static Bone fromMesh(const std::string& name, const PolygonMesh& mesh);

  const std::string& name() const;
  bool isSmooth() const;
  /// Sample points (n x 3, bone frame), their unit outward normals, and the triangles over them.
  const Eigen::MatrixX3d& samples() const;
  const Eigen::MatrixX3d& sampleNormals() const;
  const Eigen::MatrixX3i& triangles() const;
  /// Smooth bones: the surface point of each sample; empty for mesh bones.
  const std::vector<SurfacePoint>& sampleSites() const;
  /// Bounding box of the samples, widened by the tessellation error (bone frame).
  const Eigen::AlignedBox3d& bounds() const;
  /// The smooth surface (nullptr for a mesh bone).
  const ManifoldSurface* surface() const;
  /// Upper bound of the distance between the sample triangles and the bone's exact surface, mm
  /// (0 for mesh bones).
  double tessellationError() const;

  /// The exact closest point of the bone to x (bone frame) when it lies within maxDistance;
  /// std::nullopt otherwise (Embree culls on the sample triangles with the radius padded by the
  /// tessellation error, so nothing within maxDistance is missed). Throws InvalidInput for non-finite x.
  std::optional<BoneFoot> closestPoint(const Eigen::Vector3d& x,
                                       double maxDistance = std::numeric_limits<double>::infinity()) const;
  /// As closestPoint (the same global answer, within maxDistance or std::nullopt), warm-started from
  /// `seed`, e.g. the foot of a neighbouring sample: smooth bones refine the seed's region first and
  /// use its distance as the culling radius of the certified global search
  /// (SurfaceQuery::closestPointSeeded). An invalid seed site, or a mesh bone: closestPoint.
  /// `exact`, when given, receives the exact distance whenever it was computed (also beyond
  /// maxDistance), and +inf when the point was rejected by a bound.
  std::optional<BoneFoot> closestPointSeeded(const Eigen::Vector3d& x, double maxDistance, const BoneFoot& seed,
                                             BoneFoot* exact = nullptr) const;
  /// As above, seeded with a model of this bone's surface at a neighbour's foot (FootModel): the
  /// seed's region is refined without an evaluation at the seed, to the same answer. `model`, when
  /// given, receives the answer's model whenever `exact` receives a distance (also when the seed's foot
  /// is not valid(): then the cold query's); it is left as it was otherwise. Mesh bones ignore the seed
  /// and leave `model` as it was.
  std::optional<BoneFoot> closestPointSeeded(const Eigen::Vector3d& x, double maxDistance, const FootModel& seed,
                                             BoneFoot* exact, FootModel* model) const;
  /// A traversal of the sample graph (edges of triangles()) in which every sample but the first of
  /// each connected component follows a neighbour: order[k] is the k-th sample, parent[i] the
  /// neighbour it follows (-1 for the first). Depends only on the bone; used for warm starts.
  const std::vector<int>& sampleOrder() const;
  const std::vector<int>& sampleParent() const;
  /// Smooth bones: local refinement from a previous foot (no BVH), the global answer when the seed
  /// is near it; mesh bones: the global closest point.
  BoneFoot closestPointFrom(const Eigen::Vector3d& x, const BoneFoot& seed) const;
  /// Ray origin + t * unit(direction), t in [tMin, tMax]: parameter of the first hit with the exact
  /// surface, or std::nullopt.
  std::optional<double> intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction, double tMin,
                                  double tMax) const;

 private:
  struct Impl;
  explicit Bone(std::shared_ptr<const Impl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<const Impl> impl_;
};

}  // namespace carpus::analysis
