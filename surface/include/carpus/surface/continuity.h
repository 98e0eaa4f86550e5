// Measured smoothness of a manifold surface: partition-of-unity residuals and the jumps of position
// and derivatives across quad edges, computed with truncated Taylor series of any order in the
// chart coordinates of an end vertex of each edge (never in raw (s, t), which is singular at
// extraordinary vertices). Used by tests and by `carpus inspect`.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "carpus/surface/manifold_surface.h"

namespace carpus {

/// All partial derivatives d^(i+j) S / dx^i dy^j, i + j <= order (<= 10), of S at p in the chart
/// coordinates (x, y) = (Re w, Im w) of corner `corner` of p.quad, evaluated with the formula of
/// p.quad. Entry index: (i + j)(i + j + 1) / 2 + j.
std::vector<Eigen::Vector3d> chartDerivatives(const ManifoldSurface& S, const SurfacePoint& p, int corner,
                                              int order);

struct ContinuityReport {
  /// jumps[j]: max over sampled edge points of the largest difference of a j-th derivative computed
  /// from the two quads of the edge, divided by the largest magnitude of j-th derivatives sampled.
  std::vector<double> jumps;
  int edgePoints = 0;  ///< points compared
};

/// Compares the two one-sided formulas at `samplesPerEdge` interior points of every interior edge,
/// in the chart of each end vertex, for derivative orders 0..maxOrder.
ContinuityReport measureContinuity(const ManifoldSurface& S, int maxOrder, int samplesPerEdge = 7);

/// Max |sum of normalised blend weights - 1| over `samples` random surface points.
double partitionOfUnityError(const ManifoldSurface& S, int samples, unsigned seed = 1);

}  // namespace carpus
