// Private to the analysis layer: the state every distance map starts from.
#pragma once

#include <Eigen/Core>
#include <limits>

#include "carpus/analysis/joint_space.h"

namespace carpus::analysis::internal {

/// A map of samples posed by `pose` with nothing measured yet: posed points and normals, distances
/// +inf, no nearest bone, each closest point at its sample. distanceMap and expandMap both start
/// here, so a map rebuilt from a KeptMap has the bits of the one it was kept from.
inline DistanceMap unmeasuredMap(const Eigen::MatrixX3d& samples, const Eigen::MatrixX3d& normals,
                                 const RigidTransform& pose, double maxDistance) {
  const Eigen::Index n = samples.rows();
  DistanceMap m;
  m.maxDistance = maxDistance;
  m.points = pose.applyToRows(samples);
  m.normals = normals * pose.rotation.transpose();
  m.distance = Eigen::VectorXd::Constant(n, std::numeric_limits<double>::infinity());
  m.nearest = Eigen::VectorXi::Constant(n, -1);
  m.closest = m.points;
  return m;
}

}  // namespace carpus::analysis::internal
