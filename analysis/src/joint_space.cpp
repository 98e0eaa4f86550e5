#include "carpus/analysis/joint_space.h"


#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <unordered_map>

#include "carpus/surface/error.h"
#include "map_start.h"
#include "parallel_range.h"

namespace carpus::analysis {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

using internal::parallelRange;

// Clips triangle (p, values phi = d - threshold) to phi <= 0; adds area, first moment and the
// integral of d over the clipped part.
void clipTriangle(const Eigen::Vector3d p[3], const double phi[3], double threshold, double& area,
                  Eigen::Vector3d& moment, double& integral) {
  Eigen::Vector3d poly[4];
  double val[4];
  int n = 0;
  for (int k = 0; k < 3; ++k) {
    const int l = (k + 1) % 3;
    if (phi[k] <= 0) {
      poly[n] = p[k];
      val[n++] = phi[k];
    }
    if ((phi[k] <= 0) != (phi[l] <= 0)) {
      const double s = phi[k] / (phi[k] - phi[l]);
      poly[n] = p[k] + s * (p[l] - p[k]);
      val[n++] = 0;
    }
  }
  for (int k = 1; k + 1 < n; ++k) {
    const double a = 0.5 * (poly[k] - poly[0]).cross(poly[k + 1] - poly[0]).norm();
    area += a;
    moment += a * (poly[0] + poly[k] + poly[k + 1]) / 3;
    integral += a * ((val[0] + val[k] + val[k + 1]) / 3 + threshold);
  }
}

void checkMesh(const Eigen::MatrixX3d& V, const Eigen::MatrixX3i& F, const Eigen::VectorXd& d) {
  if (d.size() != V.rows())
    CARPUS_THROW_INPUT("contact region: ", d.size(), " distances for ", V.rows(), " vertices");
  if (F.size() > 0 && (F.minCoeff() < 0 || F.maxCoeff() >= V.rows()))
    CARPUS_THROW_INPUT("contact region: a triangle has a vertex index out of range [0, ", V.rows(), ")");
  for (Eigen::Index i = 0; i < d.size(); ++i)
    if (std::isnan(d[i])) CARPUS_THROW_INPUT("contact region: the distance of vertex ", i, " is NaN");
}

}  // namespace

DistanceMap distanceMap(const PosedBone& A, const std::vector<PosedBone>& others, const DistanceMapOptions& options) {
  if (!A.bone) CARPUS_THROW_INPUT("distance map: no bone A");
  if (others.empty()) CARPUS_THROW_INPUT("distance map of bone '", A.bone->name(), "': no other bone");
  for (const PosedBone& b : others)
    if (!b.bone) CARPUS_THROW_INPUT("distance map of bone '", A.bone->name(), "': a null other bone");
  if (!(options.maxDistance > 0))
    CARPUS_THROW_INPUT("distance map: the maximum distance must be > 0 mm, got ", options.maxDistance);
  const Bone& a = *A.bone;
  const int n = static_cast<int>(a.samples().rows());
  DistanceMap m = internal::unmeasuredMap(a.samples(), a.sampleNormals(), A.pose, options.maxDistance);
  if (options.alongNormal) m.normalDistance = Eigen::VectorXd::Constant(n, kInf);

  // Bone frame of each other bone: y = inv(pose_j) x_world. Bones whose padded box is farther than
  // maxDistance from A's posed box are skipped.
  const std::size_t nb = others.size();
  std::vector<RigidTransform> toBone(nb);
  std::vector<char> active(nb, 0);
  Eigen::AlignedBox3d boxA(m.points.colwise().minCoeff().transpose(), m.points.colwise().maxCoeff().transpose());
  for (std::size_t j = 0; j < nb; ++j) {
    toBone[j] = others[j].pose.inverse();
    const Eigen::AlignedBox3d& bb = others[j].bone->bounds();
    Eigen::AlignedBox3d world;
    for (int c = 0; c < 8; ++c) world.extend(others[j].pose.apply(bb.corner(static_cast<Eigen::AlignedBox3d::CornerType>(c))));
    const double gap = (boxA.min() - world.max()).cwiseMax(world.min() - boxA.max()).cwiseMax(0.0).norm();
    active[j] = gap <= options.maxDistance;
  }

  // Samples are visited along A's sample traversal (Bone::sampleOrder, every sample after a
  // neighbour) in fixed chunks, so each exact query on bone j is warm-started from the foot of the
  // neighbour's query (a tight, still certified global search: Bone::closestPointSeeded), and a
  // neighbour's exact distance d_p bounds this one from below by d_p - |x - x_p| (distance is
  // 1-Lipschitz): beyond the cut-off, no query at all. Chunks do not depend on the thread count, and
  // neither does any answer.
  const bool warmStarts = options.warmStarts;
  if (warmStarts) m.closestSites.assign(static_cast<std::size_t>(n), SurfacePoint{});
  const std::vector<int>& order = a.sampleOrder();
  const std::vector<int>& parent = a.sampleParent();
  std::vector<int> rank(static_cast<std::size_t>(n));
  for (int k = 0; k < n; ++k) rank[static_cast<std::size_t>(order[static_cast<std::size_t>(k)])] = k;
  struct Seed {
    // Foot on bone j of this sample's query, with the surface's model there (or the seed it
    // inherited): the next sample's seeded query refines it without an evaluation at the seed.
    FootModel model;
    double lower = 0;  // lower bound of the distance to bone j (the exact one when computed)
  };
  std::vector<Seed> seeds(static_cast<std::size_t>(n) * nb);
  constexpr int kChunk = 1024;
  const int nChunks = (n + kChunk - 1) / kChunk;
  parallelRange(nChunks, options.threads, 1, [&](int c0, int c1) {
    for (int k = c0 * kChunk; k < std::min(n, c1 * kChunk); ++k) {
      const int i = order[static_cast<std::size_t>(k)];
      const int p = parent[static_cast<std::size_t>(i)];
      const bool warm = warmStarts && p >= 0 && rank[static_cast<std::size_t>(p)] >= (k / kChunk) * kChunk;
      const Eigen::Vector3d x = m.points.row(i).transpose();
      const double h = warm ? (x - m.points.row(p).transpose()).norm() : 0.0;
      double best = kInf;
      for (std::size_t j = 0; j < nb; ++j) {
        if (!active[j]) continue;
        Seed& sd = seeds[static_cast<std::size_t>(i) * nb + j];
        if (warm) {
          const Seed& ps = seeds[static_cast<std::size_t>(p) * nb + j];
          sd.model = ps.model;
          sd.lower = ps.lower - h;
          if (sd.lower > options.maxDistance) continue;  // proven far, no query
        }
        BoneFoot exact;
        // The seed is the inherited model (a copy: the query writes the answer's model into sd.model).
        const FootModel seed = sd.model;
        const auto foot =
            others[j].bone->closestPointSeeded(toBone[j].apply(x), options.maxDistance, seed, &exact, &sd.model);
        if (std::isfinite(exact.distance)) {
          sd.lower = exact.distance;
        } else {
          sd.lower = options.maxDistance;  // rejected by a bound: farther than the cut-off
        }
        if (!foot || !(foot->signedDistance < best)) continue;
        best = foot->signedDistance;
        m.distance[i] = best;
        m.nearest[i] = static_cast<int>(j);
        m.closest.row(i) = others[j].pose.apply(foot->position).transpose();
        if (warmStarts) m.closestSites[static_cast<std::size_t>(i)] = foot->site;
      }
      if (options.alongNormal) {
        const Eigen::Vector3d nrm = m.normals.row(i).transpose();
        const bool inside = best < 0;
        const Eigen::Vector3d dir = inside ? Eigen::Vector3d(-nrm) : nrm;
        double hit = kInf;
        for (std::size_t j = 0; j < nb; ++j) {
          if (!active[j]) continue;
          const auto t = others[j].bone->intersect(toBone[j].apply(x), toBone[j].applyToVector(dir), 0,
                                                   options.maxDistance);
          if (t && *t < hit) hit = *t;
        }
        if (std::isfinite(hit)) m.normalDistance[i] = inside ? -hit : hit;
      }
    }
  });
  m.penetrating = static_cast<int>((m.distance.array() < 0).count());
  return m;
}

ContactRegion contactRegion(const Eigen::MatrixX3d& V, const Eigen::MatrixX3i& F, const Eigen::VectorXd& d,
                            double threshold, double farValue) {
  if (!std::isfinite(threshold)) CARPUS_THROW_INPUT("contact region: the threshold must be finite");
  checkMesh(V, F, d);
  ContactRegion r;
  r.threshold = threshold;
  Eigen::Vector3d moment = Eigen::Vector3d::Zero();
  double integral = 0;
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    double phi[3];
    Eigen::Vector3d p[3];
    bool any = false;
    for (int k = 0; k < 3; ++k) {
      const double dk = std::isfinite(d[F(f, k)]) ? d[F(f, k)] : farValue;
      phi[k] = dk - threshold;
      p[k] = V.row(F(f, k)).transpose();
      any = any || phi[k] <= 0;
    }
    if (!any) continue;
    clipTriangle(p, phi, threshold, r.area, moment, integral);
  }
  if (r.area > 0) {
    r.centroid = moment / r.area;
    r.meanDistance = integral / r.area;
  }
  return r;
}

std::optional<double> thresholdForArea(const Eigen::MatrixX3d& V, const Eigen::MatrixX3i& F, const Eigen::VectorXd& d,
                                       double targetArea, double farValue, double lo, double hi) {
  if (!(targetArea > 0) || !std::isfinite(targetArea))
    CARPUS_THROW_INPUT("threshold for a contact area: the target area must be a positive number, got ", targetArea);
  if (!(lo < hi)) CARPUS_THROW_INPUT("threshold for a contact area: empty interval [", lo, ", ", hi, "]");
  checkMesh(V, F, d);
  // Only triangles with a vertex below hi can contribute.
  std::vector<Eigen::Index> keep;
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    const double m = std::min({d[F(f, 0)], d[F(f, 1)], d[F(f, 2)]});
    if (m <= hi) keep.push_back(f);
  }
  Eigen::MatrixX3i G(static_cast<Eigen::Index>(keep.size()), 3);
  for (std::size_t i = 0; i < keep.size(); ++i) G.row(static_cast<Eigen::Index>(i)) = F.row(keep[i]);
  auto area = [&](double t) { return contactRegion(V, G, d, t, farValue).area; };
  if (area(hi) < targetArea) return std::nullopt;
  if (area(lo) >= targetArea) return lo;
  while (hi - lo > 1e-6) {
    const double mid = 0.5 * (lo + hi);
    (area(mid) < targetArea ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

ClosestPair closestPair(const PosedBone& A, const PosedBone& B, const DistanceMap& map) {
  if (!A.bone || !B.bone) CARPUS_THROW_INPUT("closest pair: a null bone");
  if (map.distance.size() != A.bone->samples().rows())
    CARPUS_THROW_INPUT("closest pair: the distance map does not belong to bone '", A.bone->name(), "'");
  ClosestPair out;
  if (map.distance.size() == 0) return out;
  Eigen::Index i = 0;
  const double best = map.distance.minCoeff(&i);
  if (!std::isfinite(best)) return out;
  out.distance = best;
  out.onA = map.points.row(i).transpose();
  out.onB = map.closest.row(i).transpose();
  if (best < 0) {
    out.interpenetrating = true;
    return out;
  }
  // Alternating projections: each half-step cannot increase |pA - pB|.
  const RigidTransform toA = A.pose.inverse(), toB = B.pose.inverse();
  // `out` keeps the best pair seen (it starts as the best sample); pA, pB are the current iterates.
  Eigen::Vector3d pA = out.onA, pB = out.onB;
  const double scale = std::max(1.0, A.bone->bounds().diagonal().norm());
  // The first projections are global; later ones refine locally from the previous feet (the
  // iterates move continuously, so the local answer is the global one of this pair of basins).
  std::optional<BoneFoot> fa, fb;
  for (int it = 1; it <= 500; ++it) {
    out.iterations = it;
    // The first global projections are warm-started from the best sample's site on A and its
    // foot on B (the certified global answer all the same).
    if (it == 1) {
      BoneFoot seedA;
      if (A.bone->isSmooth() && !map.closestSites.empty()) seedA.site = A.bone->sampleSites()[static_cast<std::size_t>(i)];
      fa = A.bone->closestPointSeeded(toA.apply(pB), kInf, seedA);
    } else {
      fa = A.bone->closestPointFrom(toA.apply(pB), *fa);
    }
    const Eigen::Vector3d nA = A.pose.apply(fa->position);
    if (it == 1) {
      BoneFoot seedB;
      if (static_cast<std::size_t>(i) < map.closestSites.size()) seedB.site = map.closestSites[static_cast<std::size_t>(i)];
      fb = B.bone->closestPointSeeded(toB.apply(nA), kInf, seedB);
    } else {
      fb = B.bone->closestPointFrom(toB.apply(nA), *fb);
    }
    const Eigen::Vector3d nB = B.pose.apply(fb->position);
    const double nd = (nA - nB).norm();
    if (fb->signedDistance < 0) break;  // the projection walked into B: keep the sample answer
    const double moved = std::max((nA - pA).norm(), (nB - pB).norm());
    pA = nA;
    pB = nB;
    if (nd < out.distance) {
      out.distance = nd;
      out.onA = nA;
      out.onB = nB;
    }
    // Linear convergence; the exact closest points are accurate to ~1e-12 relative.
    if (moved < 1e-10 * scale) {
      out.refined = true;
      break;
    }
  }
  return out;
}

}  // namespace carpus::analysis

// ---------------------------------------------------------------------------------------------
// ContactField

namespace carpus::analysis {

struct ContactField::Impl {
  PosedBone A, B;
  RigidTransform toA, toB;
  const DistanceMap* map = nullptr;
  double farValue = 0;
  mutable std::unordered_map<std::uint64_t, double> midpoints;
  mutable int queries = 0;
  std::vector<std::pair<double, int>> byMin;  // (smallest vertex value, triangle), ascending
  // Area-only evaluation (thresholdForArea): per triangle of byMin, its area and, once it has been
  // crossed by an iso-line, the quadratic's values at the sub-grid nodes.
  static constexpr int kSub = 8;  // sub-grid per side, as region()
  static constexpr int kNodes = (kSub + 1) * (kSub + 2) / 2;
  static int node(int a, int b) { return a * (kSub + 1) - a * (a - 1) / 2 + b; }  // a + b <= kSub
  std::vector<double> byMinArea;
  mutable std::vector<int> nodeSlot;               // per byMin entry: index into nodeValues, -1 if none yet
  mutable std::vector<std::array<double, kNodes>> nodeValues;

  double value(int i) const {
    const double d = map->distance[i];
    return std::isfinite(d) ? d : farValue;
  }

  double midpoint(int i, int j) const {
    const auto key = (static_cast<std::uint64_t>(std::min(i, j)) << 32) | static_cast<std::uint64_t>(std::max(i, j));
    const auto it = midpoints.find(key);
    if (it != midpoints.end()) return it->second;
    ++queries;
    // Seeds halfway between the endpoints' sites where both lie in one quad (within O(h^2) of the
    // answer, so Newton needs fewer steps), else the first endpoint's. The answer on B is the global
    // one for any seed, or a closer foot where the cold search's clustering misses it, so a rare
    // midpoint can differ from the old seed's (docs/benchmarks.md, eighth session).
    auto between = [](const SurfacePoint& u, const SurfacePoint& v) {
      if (!u.valid()) return v;
      if (!v.valid() || u.quad != v.quad) return u;
      return SurfacePoint{u.quad, 0.5 * (u.s + v.s), 0.5 * (u.t + v.t)};
    };
    Eigen::Vector3d p = 0.5 * (map->points.row(i) + map->points.row(j)).transpose();
    const Bone& a = *A.bone;
    if (a.isSmooth()) {
      BoneFoot seed;
      seed.site = between(a.sampleSites()[static_cast<std::size_t>(i)], a.sampleSites()[static_cast<std::size_t>(j)]);
      p = A.pose.apply(a.closestPointFrom(toA.apply(p), seed).position);
    }
    // Warm start on B from the endpoints' feet.
    BoneFoot seedB;
    if (!map->closestSites.empty())
      seedB.site = between(map->closestSites[static_cast<std::size_t>(i)], map->closestSites[static_cast<std::size_t>(j)]);
    const auto f = B.bone->closestPointSeeded(toB.apply(p), farValue, seedB);
    const double d = f ? f->signedDistance : farValue;
    midpoints.emplace(key, d);
    return d;
  }
};

namespace {
// Area fraction of a triangle where the linear interpolant of the vertex values v is <= 0.
double belowFraction(double v0, double v1, double v2) {
  if (v0 > v1) std::swap(v0, v1);
  if (v1 > v2) std::swap(v1, v2);
  if (v0 > v1) std::swap(v0, v1);
  if (v2 <= 0) return 1;
  if (v0 > 0) return 0;
  if (v1 > 0) return v0 * v0 / ((v0 - v1) * (v0 - v2));  // one vertex below: a corner triangle
  return 1 - v2 * v2 / ((v2 - v0) * (v2 - v1));         // one vertex above
}
}  // namespace

double ContactField::areaBelow(double threshold) const {
  const Impl& m = *impl_;
  const Eigen::MatrixX3i& F = m.A.bone->triangles();
  constexpr int N = Impl::kSub;
  double area = 0;
  for (std::size_t e = 0; e < m.byMin.size(); ++e) {
    const auto& [lo, fi] = m.byMin[e];
    if (lo > threshold) break;
    const int i0 = F(fi, 0), i1 = F(fi, 1), i2 = F(fi, 2);
    const double d0 = m.value(i0), d1 = m.value(i1), d2 = m.value(i2);
    const double A = m.byMinArea[e];
    const bool far = !std::isfinite(m.map->distance[i0]) || !std::isfinite(m.map->distance[i1]) ||
                     !std::isfinite(m.map->distance[i2]);
    if (std::max({d0, d1, d2}) <= threshold || far) {
      area += A * belowFraction(d0 - threshold, d1 - threshold, d2 - threshold);
      continue;
    }
    int& slot = m.nodeSlot[e];
    if (slot < 0) {
      const double m01 = m.midpoint(i0, i1), m12 = m.midpoint(i1, i2), m20 = m.midpoint(i2, i0);
      std::array<double, Impl::kNodes> v;
      for (int a = 0; a <= N; ++a)
        for (int b = 0; a + b <= N; ++b) {
          const double l1 = static_cast<double>(a) / N, l2 = static_cast<double>(b) / N, l0 = 1 - l1 - l2;
          v[Impl::node(a, b)] = d0 * l0 * (2 * l0 - 1) + d1 * l1 * (2 * l1 - 1) + d2 * l2 * (2 * l2 - 1) +
                                4 * (m01 * l0 * l1 + m12 * l1 * l2 + m20 * l2 * l0);
        }
      slot = static_cast<int>(m.nodeValues.size());
      m.nodeValues.push_back(v);
    }
    const auto& v = m.nodeValues[static_cast<std::size_t>(slot)];
    double frac = 0;
    for (int a = 0; a < N; ++a)
      for (int b = 0; a + b < N; ++b) {
        frac += belowFraction(v[Impl::node(a, b)] - threshold, v[Impl::node(a + 1, b)] - threshold,
                              v[Impl::node(a, b + 1)] - threshold);
        if (a + b + 1 < N)
          frac += belowFraction(v[Impl::node(a + 1, b)] - threshold, v[Impl::node(a + 1, b + 1)] - threshold,
                                v[Impl::node(a, b + 1)] - threshold);
      }
    area += A * frac / (N * N);  // the N^2 sub-triangles of a planar triangle have equal areas
  }
  return area;
}

ContactField::ContactField(const PosedBone& A, const PosedBone& B, const DistanceMap& map) : impl_(std::make_unique<Impl>()) {
  if (!A.bone || !B.bone) CARPUS_THROW_INPUT("contact field: a null bone");
  if (map.distance.size() != A.bone->samples().rows() || map.points.rows() != map.distance.size())
    CARPUS_THROW_INPUT("contact field: the distance map does not belong to bone '", A.bone->name(), "'");
  impl_->A = A;
  impl_->B = B;
  impl_->toA = A.pose.inverse();
  impl_->toB = B.pose.inverse();
  impl_->map = &map;
  impl_->farValue = map.maxDistance;
  const Eigen::MatrixX3i& F = A.bone->triangles();
  impl_->byMin.reserve(static_cast<std::size_t>(F.rows()));
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    const double lo = std::min({impl_->value(F(f, 0)), impl_->value(F(f, 1)), impl_->value(F(f, 2))});
    if (lo < impl_->farValue) impl_->byMin.emplace_back(lo, static_cast<int>(f));
  }
  std::sort(impl_->byMin.begin(), impl_->byMin.end());
  const Eigen::MatrixX3d& V = map.points;
  impl_->byMinArea.reserve(impl_->byMin.size());
  for (const auto& [lo, f] : impl_->byMin)
    impl_->byMinArea.push_back(
        0.5 * (V.row(F(f, 1)) - V.row(F(f, 0))).cross(V.row(F(f, 2)) - V.row(F(f, 0))).norm());
  impl_->nodeSlot.assign(impl_->byMin.size(), -1);
}

ContactField::~ContactField() = default;

int ContactField::midpointQueries() const { return impl_->queries; }

ContactRegion ContactField::region(double threshold) const {
  if (!std::isfinite(threshold)) CARPUS_THROW_INPUT("contact region: the threshold must be finite");
  const Impl& m = *impl_;
  const Eigen::MatrixX3i& F = m.A.bone->triangles();
  const Eigen::MatrixX3d& V = m.map->points;
  constexpr int N = 8;  // sub-grid per side on triangles the iso-line crosses
  ContactRegion r;
  r.threshold = threshold;
  Eigen::Vector3d moment = Eigen::Vector3d::Zero();
  double integral = 0;
  // Triangles whose smallest vertex value is above the threshold are skipped (the quadratic's
  // interior minimum below all three vertex values is not looked for: it only matters for regions
  // smaller than one sample triangle).
  for (const auto& [lo, fi] : m.byMin) {
    if (lo > threshold) break;
    const Eigen::Index f = fi;
    const int i0 = F(f, 0), i1 = F(f, 1), i2 = F(f, 2);
    const double d0 = m.value(i0), d1 = m.value(i1), d2 = m.value(i2);
    const double hi = std::max({d0, d1, d2});
    const Eigen::Vector3d p[3] = {V.row(i0).transpose(), V.row(i1).transpose(), V.row(i2).transpose()};
    const bool far = !std::isfinite(m.map->distance[i0]) || !std::isfinite(m.map->distance[i1]) ||
                     !std::isfinite(m.map->distance[i2]);
    if (hi <= threshold || far) {
      const double phi[3] = {d0 - threshold, d1 - threshold, d2 - threshold};
      clipTriangle(p, phi, threshold, r.area, moment, integral);
      continue;
    }
    const double m01 = m.midpoint(i0, i1), m12 = m.midpoint(i1, i2), m20 = m.midpoint(i2, i0);
    auto q = [&](double l0, double l1) {
      const double l2 = 1 - l0 - l1;
      return d0 * l0 * (2 * l0 - 1) + d1 * l1 * (2 * l1 - 1) + d2 * l2 * (2 * l2 - 1) + 4 * (m01 * l0 * l1 + m12 * l1 * l2 + m20 * l2 * l0);
    };
    // Grid node (a, b): barycentric l1 = a / N, l2 = b / N.
    double val[N + 1][N + 1];
    Eigen::Vector3d pos[N + 1][N + 1];
    for (int a = 0; a <= N; ++a)
      for (int b = 0; a + b <= N; ++b) {
        const double l1 = static_cast<double>(a) / N, l2 = static_cast<double>(b) / N, l0 = 1 - l1 - l2;
        val[a][b] = q(l0, l1) - threshold;
        pos[a][b] = l0 * p[0] + l1 * p[1] + l2 * p[2];
      }
    for (int a = 0; a < N; ++a)
      for (int b = 0; a + b < N; ++b) {
        {
          const Eigen::Vector3d sp[3] = {pos[a][b], pos[a + 1][b], pos[a][b + 1]};
          const double sv[3] = {val[a][b], val[a + 1][b], val[a][b + 1]};
          clipTriangle(sp, sv, threshold, r.area, moment, integral);
        }
        if (a + b + 1 < N) {
          const Eigen::Vector3d sp[3] = {pos[a + 1][b], pos[a + 1][b + 1], pos[a][b + 1]};
          const double sv[3] = {val[a + 1][b], val[a + 1][b + 1], val[a][b + 1]};
          clipTriangle(sp, sv, threshold, r.area, moment, integral);
        }
      }
  }
  if (r.area > 0) {
    r.centroid = moment / r.area;
    r.meanDistance = integral / r.area;
  }
  return r;
}

std::optional<double> ContactField::thresholdForArea(double targetArea, double lo, double hi) const {
  if (!(targetArea > 0) || !std::isfinite(targetArea))
    CARPUS_THROW_INPUT("threshold for a contact area: the target area must be a positive number, got ", targetArea);
  if (!(lo < hi)) CARPUS_THROW_INPUT("threshold for a contact area: empty interval [", lo, ", ", hi, "]");
  if (hi >= impl_->farValue)
    CARPUS_THROW_INPUT("threshold for a contact area: the interval end ", hi, " mm must be below the distance map's cut-off ",
                       impl_->farValue, " mm");
  const Impl& m = *impl_;
  // areaBelow(t) counts only triangles with a vertex value <= t, so their total area bounds it.
  double reachable = 0;
  for (std::size_t e = 0; e < m.byMin.size() && m.byMin[e].first <= hi; ++e) reachable += m.byMinArea[e];
  if (reachable < targetArea) return std::nullopt;
  // The bracket is found near the root of the linear-interpolation area (vertex values only, no
  // queries), which lies within a few hundredths of a millimetre of the refined root: only iso-lines
  // near the answer are refined (their edge-midpoint queries), not the whole interval's. The answer
  // is the root of the refined area all the same, and does not depend on earlier calls (only the
  // cache of midpoint distances does).
  auto linearArea = [&](double t) {
    const Eigen::MatrixX3i& F = m.A.bone->triangles();
    double area = 0;
    for (std::size_t e = 0; e < m.byMin.size() && m.byMin[e].first <= t; ++e) {
      const int f = m.byMin[e].second;
      area += m.byMinArea[e] * belowFraction(m.value(F(f, 0)) - t, m.value(F(f, 1)) - t, m.value(F(f, 2)) - t);
    }
    return area;
  };
  double l = lo, h = hi;
  for (int it = 0; it < 40 && h - l > 1e-3; ++it) {
    const double mid = 0.5 * (l + h);
    (linearArea(mid) < targetArea ? l : h) = mid;
  }
  const double guess = 0.5 * (l + h);
  double a = lo, b = hi, fa = 0, fb = 0;
  {
    double t = guess, ft = areaBelow(t) - targetArea;
    // First step: the linear area's slope turns the refined area's miss into a threshold change.
    const double slope = (linearArea(std::min(hi, guess + 0.01)) - linearArea(std::max(lo, guess - 0.01))) /
                         (std::min(hi, guess + 0.01) - std::max(lo, guess - 0.01));
    double step = std::clamp(slope > 0 ? 2 * std::abs(ft) / slope : 0.01, 1e-4, 0.1);
    if (ft < 0) {
      a = t;
      fa = ft;
      while (true) {  // up until the refined area reaches the target
        t = std::min(hi, t + step);
        ft = areaBelow(t) - targetArea;
        if (ft >= 0) {
          b = t;
          fb = ft;
          break;
        }
        if (t >= hi) return std::nullopt;
        a = t;
        fa = ft;
        step *= 2;
      }
    } else {
      b = t;
      fb = ft;
      while (true) {  // down until it falls below
        if (t <= lo) return lo;
        t = std::max(lo, t - step);
        ft = areaBelow(t) - targetArea;
        if (ft < 0) {
          a = t;
          fa = ft;
          break;
        }
        b = t;
        fb = ft;
        step *= 2;
      }
    }
  }
  // The area is continuous and non-decreasing in the threshold: safeguarded secant (regula falsi
  // with the Illinois modification) on the bracket [a, b], to 1e-6 mm; a few area evaluations.
  int side = 0;
  for (int it = 0; it < 100 && b - a > 1e-6; ++it) {
    double c = fb != fa ? b - fb * (b - a) / (fb - fa) : 0.5 * (a + b);
    if (!(c > a && c < b)) c = 0.5 * (a + b);
    const double fc = areaBelow(c) - targetArea;
    if (fc == 0) return c;
    if ((fc < 0) == (fa < 0)) {
      a = c;
      fa = fc;
      if (side == -1) fb *= 0.5;
      side = -1;
    } else {
      b = c;
      fb = fc;
      if (side == 1) fa *= 0.5;
      side = 1;
    }
    // Tighten to 1e-6: once the secant point is close, bracket it.
    if (b - a > 1e-6 && std::abs(fc) < 1e-9 * targetArea) return c;
  }
  return 0.5 * (a + b);
}

}  // namespace carpus::analysis