// Exhaustive closest-point reference for the tests: distances to a dense (quad, s, t) grid, then
// Newton (local refinement) from the best grid sample of every quad within a margin of the best.
#pragma once

#include <limits>
#include <vector>

#include "carpus/surface/closest_point.h"

namespace carpus::test {

struct BruteForce {
  const SurfaceQuery& query;
  std::vector<SurfacePoint> sites;
  Eigen::MatrixX3d positions;
  BruteForce(const SurfaceQuery& q, int n) : query(q) {
    const ManifoldSurface& S = q.surface();
    for (int quad = 0; quad < S.nQuads(); ++quad)
      for (int i = 0; i <= n; ++i)
        for (int j = 0; j <= n; ++j) sites.push_back({quad, double(i) / n, double(j) / n});
    positions.resize(static_cast<Eigen::Index>(sites.size()), 3);
    for (std::size_t k = 0; k < sites.size(); ++k) positions.row(static_cast<Eigen::Index>(k)) = S.position(sites[k]).transpose();
  }
  // Refines from the best grid sample of every quad whose best sample is within `margin` of the
  // overall best (every region that can hold the minimum).
  ClosestPoint operator()(const Eigen::Vector3d& x, double margin) const {
    const Eigen::VectorXd d = (positions.rowwise() - x.transpose()).rowwise().norm();
    const double best = d.minCoeff();
    const int nq = query.surface().nQuads();
    std::vector<Eigen::Index> bestOfQuad(nq, -1);
    for (Eigen::Index k = 0; k < d.size(); ++k) {
      if (d[k] > best + margin) continue;
      Eigen::Index& b = bestOfQuad[sites[k].quad];
      if (b < 0 || d[k] < d[b]) b = k;
    }
    ClosestPoint out;
    out.distance = std::numeric_limits<double>::infinity();
    for (Eigen::Index k : bestOfQuad) {
      if (k < 0) continue;
      const ClosestPoint c = query.closestPointFrom(x, sites[k]);
      if (c.distance < out.distance) out = c;
    }
    return out;
  }
};

}  // namespace carpus::test
