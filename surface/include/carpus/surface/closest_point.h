// SurfaceQuery: exact closest points and ray hits on a manifold surface.
// Embree (float) culls candidates on the surface's tessellation with a radius padded by the
// tessellation error bound, so the true nearest region is never culled; every candidate region is
// then refined in double by damped Newton on the smooth surface, in the chart of the nearest quad
// corner, moving between charts as the iterate crosses quads (design.md 2.6, docs/closest_point.md).
// Built once, then const: queries are thread-safe.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <optional>
#include <vector>

#include "carpus/surface/error.h"
#include "carpus/surface/manifold_surface.h"
#include "carpus/surface/tessellation.h"

namespace carpus {

/// The largest coordinate magnitude (mm) of a query point (or ray origin) that the queries accept:
/// beyond it squared distances would overflow a double. Queries throw InvalidInput for such points.
inline constexpr double kMaxQueryCoordinate = 1e150;  // (the messages quote it as "1e150")

/// Whether a finite point (or row) lies beyond kMaxQueryCoordinate in some coordinate.
template <typename Derived>
bool beyondQueryRange(const Eigen::MatrixBase<Derived>& x) {
  return x.cwiseAbs().maxCoeff() > kMaxQueryCoordinate;
}

struct SurfaceQueryOptions {
  int resolution = 4;            ///< tessellation cells per quad side for the Embree BVH
  int maxIterations = 40;        ///< Newton iterations per candidate
  double tolerance = 1e-12;      ///< convergence: |step| < tolerance * surface size, or tangent residual
  double errorSafety = 1.5;      ///< factor on the sampled tessellation error for the padded radius
  bool buildIndex = true;        ///< false: no tessellation or BVH; only warm-started queries (closestPointFrom)
  /// false: no triangle BVH, which only intersect() and tessellationDistance() use (they then throw);
  /// the closest-point queries do not need it (a fit's projections: ~14% of an index build).
  bool rayIndex = true;
  /// Global queries refine every candidate region that could hold a closer point. The default (false)
  /// takes a candidate near an already refined region to lie in that region's basin (up to four are
  /// refined anyway). Where the distance is nearly flat over a wide area (points near the focal surface
  /// of a concave region) two minima can lie that close: on a fitted capitate, 0.05% of points within
  /// +-2 mm (moved along random directions; 0.45% of points moved along the normal) got a local minimum
  /// up to 0.014 mm farther than the global one. With exact = true none did, at 1.5-3.5x the time
  /// (docs/closest_point.md, "The exact option"; docs/benchmarks.md, "A real bone").
  bool exact = false;
};

/// Result of one closest-point query. Never NaN.
struct ClosestPoint {
  SurfacePoint foot;                                     ///< (quad, s, t) of the foot point
  Eigen::Vector3d position = Eigen::Vector3d::Zero();    ///< S(foot), mm
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();     ///< unit outward normal at the foot
  double distance = 0;        ///< |x - S(foot)|, mm (0 for points on the surface)
  double signedDistance = 0;  ///< distance, negative when x is on the inner side of the normal
  int iterations = 0;         ///< Newton iterations of the winning candidate
  int candidates = 0;         ///< distinct candidate regions refined
  bool onBoundary = false;    ///< the foot lies on the surface's open boundary
  Status status = Status::Success;  ///< Success, or NoConvergence after maxIterations
};

/// The smooth surface's second-order model at a query's foot: position and derivatives in the chart
/// of one corner of the foot's quad. A warm query seeded with it takes its first Newton step from the
/// model instead of evaluating the surface at the seed: one evaluation fewer per query (about a
/// quarter of a warm query's time; docs/closest_point.md, "Seed models"). The answer is certified by
/// the exact evaluations that follow, so a model of another surface is no error, only a poorer start.
struct FootModel {
  SurfacePoint foot;  ///< the foot point (the plain seed)
  int chart = -1;     ///< chart (manifold vertex) of the derivatives; -1: no model, foot alone
  Eigen::Vector2d w = Eigen::Vector2d::Zero();  ///< chart coordinate (Re w, Im w) of the foot
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  ///< S at the foot, mm
  Eigen::Vector3d du = Eigen::Vector3d::Zero(), dv = Eigen::Vector3d::Zero();  ///< dS/dRe w, dS/dIm w
  Eigen::Vector3d duu = Eigen::Vector3d::Zero(), duv = Eigen::Vector3d::Zero(), dvv = Eigen::Vector3d::Zero();
  bool hasModel() const { return chart >= 0; }
};

/// Result of a ray cast refined on the smooth surface.
struct RayHit {
  bool hit = false;
  double t = 0;  ///< ray parameter: point = origin + t * direction (direction normalised), mm
  SurfacePoint foot;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
  Status status = Status::Success;
};

class SurfaceQuery {
 public:
  /// Tessellates `surface` and builds the Embree BVH (unless options.buildIndex is false). The surface
  /// is copied (shared topology).
  explicit SurfaceQuery(const ManifoldSurface& surface, const SurfaceQueryOptions& options = {});
  ~SurfaceQuery();
  SurfaceQuery(SurfaceQuery&&) noexcept;
  SurfaceQuery& operator=(SurfaceQuery&&) noexcept;
  SurfaceQuery(const SurfaceQuery&) = delete;
  SurfaceQuery& operator=(const SurfaceQuery&) = delete;

  const ManifoldSurface& surface() const;
  const Tessellation& tessellation() const;
  /// Sampled bound on the distance between tessellation and smooth surface (mm), times errorSafety.
  double tessellationError() const;

  /// Globally closest point of the smooth surface to x. Throws InvalidInput for non-finite x.
  ClosestPoint closestPoint(const Eigen::Vector3d& x) const;
  /// The same answer, and in `model` (when non-null) the surface's model at the foot, to seed a later
  /// query (e.g. a neighbouring sample's closestPointSeeded) without an evaluation at its seed.
  ClosestPoint closestPoint(const Eigen::Vector3d& x, FootModel* model) const;
  /// Globally closest point, warm-started: the region around `seed` (e.g. a neighbouring query's foot)
  /// is refined first and its distance bounds the BVH culling radius, so the candidate search is
  /// tight; the candidate triangle holding the refined seed foot counts as refined, and every other
  /// region that could be closer is still refined (the same certificate as closestPoint). The answer
  /// is closestPoint's (to the Newton tolerance, ~1e-12 mm) or closer, for any seed.
  ClosestPoint closestPointSeeded(const Eigen::Vector3d& x, const SurfacePoint& seed) const;
  /// closestPointSeeded with a cut-off: nullopt when the surface is certainly farther than
  /// maxDistance (mayBeWithin's test, run only when the refined seed lies beyond maxDistance);
  /// otherwise the same answer as closestPointSeeded, which may then lie beyond maxDistance.
  std::optional<ClosestPoint> closestPointSeeded(const Eigen::Vector3d& x, const SurfacePoint& seed,
                                                 double maxDistance) const;
  /// closestPointSeeded from a seed model (e.g. a neighbouring query's, on this surface): the seed's
  /// region is refined from the model without an evaluation at the seed; the same certified answer.
  /// `model`, when given, receives the answer's model (untouched when nullopt is returned). Throws
  /// InvalidInput for an inconsistent model (as closestPointFrom).
  std::optional<ClosestPoint> closestPointSeeded(const Eigen::Vector3d& x, const FootModel& seed, double maxDistance,
                                                 FootModel* model = nullptr) const;
  /// Local refinement from a seed (e.g. the previous foot point): no BVH query. Finds the closest
  /// point of the region around the seed; the global answer when the seed is near it.
  ClosestPoint closestPointFrom(const Eigen::Vector3d& x, const SurfacePoint& seed) const;
  /// closestPointFrom from a seed model (e.g. an earlier query's, on this surface): the first step
  /// needs no evaluation. `model`, when given, receives the answer's own model (chart -1 when the
  /// last step left none, e.g. without convergence). Throws InvalidInput for an inconsistent model.
  ClosestPoint closestPointFrom(const Eigen::Vector3d& x, const FootModel& seed, FootModel* model = nullptr) const;

  /// Batch: the rows of X (n x 3), processed in spatially sorted order, in parallel over `threads`
  /// (0 = all cores). Results are identical for any thread count. Throws InvalidInput naming the
  /// first non-finite row.
  std::vector<ClosestPoint> closestPoints(const Eigen::Ref<const Eigen::MatrixX3d>& X, int threads = 0) const;
  /// The same answers, and in `models` (resized to n) each answer's FootModel, to seed later warm queries.
  std::vector<ClosestPoint> closestPoints(const Eigen::Ref<const Eigen::MatrixX3d>& X, int threads,
                                          std::vector<FootModel>* models) const;
  /// Batch warm start: row i refined from seeds[i] (local: no BVH query, no certificate).
  std::vector<ClosestPoint> closestPointsFrom(const Eigen::Ref<const Eigen::MatrixX3d>& X,
                                              const std::vector<SurfacePoint>& seeds, int threads = 0) const;
  /// Batch warm start from seed models (closestPointFrom with a FootModel per row); `models`, when
  /// given, receives the answers' models (it may be the seeds' own vector).
  std::vector<ClosestPoint> closestPointsFrom(const Eigen::Ref<const Eigen::MatrixX3d>& X,
                                              const std::vector<FootModel>& seeds, int threads = 0,
                                              std::vector<FootModel>* models = nullptr) const;
  /// Batch certified warm start: row i is closestPointSeeded(X.row(i), seeds[i]), the global answer
  /// (closestPoints' or closer); a seed that is not valid() (e.g. quad -1) gives closestPoint's. Identical for any
  /// thread count. Throws InvalidInput naming the first non-finite row or out-of-range seed.
  std::vector<ClosestPoint> closestPointsSeeded(const Eigen::Ref<const Eigen::MatrixX3d>& X,
                                                const std::vector<SurfacePoint>& seeds, int threads = 0) const;
  /// The same from seed models (closestPointSeeded with a FootModel per row; a row whose foot is not
  /// valid() gets closestPoint's answer); `models`, when given, receives the answers' models and may
  /// be the seeds' own vector. Throws InvalidInput naming the first non-finite row or bad seed.
  std::vector<ClosestPoint> closestPointsSeeded(const Eigen::Ref<const Eigen::MatrixX3d>& X,
                                                const std::vector<FootModel>& seeds, int threads,
                                                std::vector<FootModel>* models = nullptr) const;

  /// First intersection of the ray origin + t d, t in [tMin, tMax], with the smooth surface
  /// (Embree hit on the tessellation refined by Newton). d need not be unit.
  RayHit intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction, double tMin = 0,
                   double tMax = 1e30) const;

  /// False only when the smooth surface is certainly farther than `distance` from x (every
  /// tessellation triangle, less its padded one-sided error, lies beyond it); true otherwise. A
  /// cheap culling test for queries with a cut-off: no Newton, the BVH stops at the first triangle.
  bool mayBeWithin(const Eigen::Vector3d& x, double distance) const;
  /// Raw Embree closest point on the float tessellation (the baseline a mesh-only tool gives):
  /// distance in mm and triangle index. For benchmarks and checks.
  double tessellationDistance(const Eigen::Vector3d& x, int* triangle = nullptr) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Closest point of triangle (a, b, c) to p, in double; returns the point, and barycentric
/// coordinates (of a, b, c) in `bary` when non-null.
Eigen::Vector3d closestPointOnTriangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                       const Eigen::Vector3d& b, const Eigen::Vector3d& c,
                                       Eigen::Vector3d* bary = nullptr);

}  // namespace carpus
