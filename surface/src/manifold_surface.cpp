#include "carpus/surface/manifold_surface.h"

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <list>
#include <mutex>
#include <tbb/parallel_for.h>
#include <type_traits>

#include "bspline.h"
#include "evaluation_isa.h"
#include "carpus/surface/error.h"

namespace carpus {
namespace {

using detail::BSplineBasis1D;
using detail::kMaxDegree;

// Holomorphic chart coordinate w of a corner as a function of the evaluation's base coordinate:
// value, first and second complex derivatives.
struct Holo {
  Complex w, d1, d2;
};

// cornerHolo away from exponent 1 (an extraordinary vertex's chart): w = rotation z^e.
[[gnu::noinline]] Holo cornerHoloPower(const CornerMap& c, Complex z) {
  Holo h;
  h.w = c.chartCoordinate(z);
  if (absFast(z) == 0.0) {  // chart centre: (s, t) is singular here; report zero derivatives
    h.d1 = h.d2 = Complex(0, 0);
    return h;
  }
  const double e = c.exponent;
  const Complex wz = h.w * c.alpha / z;  // w alpha / z
  h.d1 = e * wz;
  h.d2 = (e * (e - 1.0)) * wz * (c.alpha / z);
  return h;
}

// w, dw/dzeta, d2w/dzeta2 for zeta = s + i t. The regular vertex's affine map inline, the power map
// out of line.
[[gnu::always_inline]] inline Holo cornerHolo(const CornerMap& c, double s, double t) {
  const Complex z = c.cornerCoordinate(s, t);
  if (c.exponent != 1.0) return cornerHoloPower(c, z);
  Holo h;
  h.w = c.rotation * z;
  h.d1 = c.rotation * c.alpha;
  h.d2 = Complex(0, 0);
  return h;
}

// Real first and second derivatives of f(w) w.r.t. base coordinates (x, y), given the gradient and
// Hessian of f in (u, v) = (Re w, Im w) and the holomorphic derivatives of w.
template <typename T>
struct Chain {
  T x, y, xx, xy, yy;
};

// The chain rule on the components of dw/dx = (ax, ay) and d2w/dx2 = (cx, cy): scalars (C = double)
// or one chart per lane of a vector (C = V4, the AVX2 build), the same expressions.
template <typename T, typename C>
[[gnu::always_inline]] inline Chain<T> chainFull(const C& ax, const C& ay, const C& cx, const C& cy, const T& fu,
                                                 const T& fv, const T& fuu, const T& fuv, const T& fvv) {
  const C bx = -ay, by = ax;  // dw/dy = i dw/dx; d2w/dxdy = i d2w/dx2; d2w/dy2 = -d2w/dx2
  Chain<T> r;
  r.x = fu * ax + fv * ay;
  r.y = fu * bx + fv * by;
  r.xx = fuu * (ax * ax) + fuv * (2 * ax * ay) + fvv * (ay * ay) + fu * cx + fv * cy;
  r.xy = fuu * (ax * bx) + fuv * (ax * by + ay * bx) + fvv * (ay * by) + fu * (-cy) + fv * cx;
  r.yy = fuu * (bx * bx) + fuv * (2 * bx * by) + fvv * (by * by) - fu * cx - fv * cy;
  return r;
}

// chainFull when d2w/dzeta2 = 0 (w affine in the base coordinates).
template <typename T, typename C>
[[gnu::always_inline]] inline Chain<T> chainAffine(const C& ax, const C& ay, const T& fu, const T& fv, const T& fuu,
                                                   const T& fuv, const T& fvv) {
  const C bx = -ay, by = ax;
  Chain<T> r;
  r.x = fu * ax + fv * ay;
  r.y = fu * bx + fv * by;
  r.xx = fuu * (ax * ax) + fuv * (2 * ax * ay) + fvv * (ay * ay);
  r.xy = fuu * (ax * bx) + fuv * (ax * by + ay * bx) + fvv * (ay * by);
  r.yy = fuu * (bx * bx) + fuv * (2 * bx * by) + fvv * (by * by);
  return r;
}

template <typename T>
[[gnu::always_inline]] inline Chain<T> chainRule(const Holo& h, const T& fu, const T& fv, const T& fuu, const T& fuv, const T& fvv) {
  return chainFull<T, double>(h.d1.real(), h.d1.imag(), h.d2.real(), h.d2.imag(), fu, fv, fuu, fuv, fvv);
}

template <typename T>
[[gnu::always_inline]] inline Chain<T> chainRuleAffine(const Holo& h, const T& fu, const T& fv, const T& fuu, const T& fuv, const T& fvv) {
  return chainAffine<T, double>(h.d1.real(), h.d1.imag(), fu, fv, fuu, fuv, fvv);
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Topology

namespace {

SurfaceOptions resolveOptions(SurfaceOptions o) {
  if (o.levels < 1 || o.levels > 6) CARPUS_THROW_INPUT("surface levels must be in [1, 6], got ", o.levels);
  if (o.k < 1) CARPUS_THROW_INPUT("surface continuity k must be >= 1 (or infinity), got ", o.k);
  const bool inf = o.k == kSmoothInfinity;
  if (o.degree == 0) o.degree = inf ? 5 : o.k + 1;
  if (!inf && o.degree < o.k + 1)
    CARPUS_THROW_INPUT("patch degree must be >= k + 1 = ", o.k + 1, " for a C^", o.k, " surface, got ", o.degree);
  if (o.degree < 1 || o.degree > kMaxDegree)
    CARPUS_THROW_INPUT("patch degree must be in [1, ", kMaxDegree, "], got ", o.degree);
  if (o.grid == 0) o.grid = inf ? o.degree + 1 : o.degree + 2;
  if (inf && o.grid != o.degree + 1)
    CARPUS_THROW_INPUT("a C^inf surface needs single polynomial patches: grid must be degree + 1 = ",
                       o.degree + 1, ", got ", o.grid);
  if (o.grid <= o.degree || o.grid > 16)
    CARPUS_THROW_INPUT("patch grid must be in [degree + 1, 16] = [", o.degree + 1, ", 16], got ", o.grid);
  if (o.limitDepth < 1 || o.limitDepth > 6)
    CARPUS_THROW_INPUT("limit sampling depth must be in [1, 6], got ", o.limitDepth);
  if (!(o.smoothing >= 0) || !std::isfinite(o.smoothing))
    CARPUS_THROW_INPUT("patch smoothing must be finite and >= 0, got ", o.smoothing);
  return o;
}

}  // namespace

Eigen::MatrixXd controlGridThinPlate(int m) {
  const int n = m * m;
  Eigen::MatrixXd E = Eigen::MatrixXd::Zero(n, n);
  auto add = [&](std::initializer_list<std::pair<int, double>> row) {
    for (auto [i, a] : row)
      for (auto [j, b] : row) E(i, j) += a * b;
  };
  const double s = std::sqrt(2.0);
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < m; ++j) {
      if (i + 2 < m) add({{i * m + j, 1.0}, {(i + 1) * m + j, -2.0}, {(i + 2) * m + j, 1.0}});
      if (j + 2 < m) add({{i * m + j, 1.0}, {i * m + j + 1, -2.0}, {i * m + j + 2, 1.0}});
      if (i + 1 < m && j + 1 < m) add({{i * m + j, s}, {(i + 1) * m + j, -s}, {i * m + j + 1, -s}, {(i + 1) * m + j + 1, s}});
    }
  return E;
}

Eigen::VectorXd ManifoldSurface::patchBasis(Complex w) const {
  const int m = topology_->options.grid, deg = topology_->options.degree;
  const BSplineBasis1D basis(deg, m);
  double Nu[kMaxDegree + 1], Nv[kMaxDegree + 1];
  const int iu = basis.evaluate(w.real(), Nu);
  const int iv = basis.evaluate(w.imag(), Nv);
  Eigen::VectorXd out = Eigen::VectorXd::Zero(m * m);
  for (int a = 0; a <= deg; ++a)
    for (int b = 0; b <= deg; ++b) out[(iu + a) * m + iv + b] = Nu[a] * Nv[b];
  return out;
}

namespace {

std::shared_ptr<const SurfaceTopology> buildTopologyUncached(const PolyhedronTopology& generator,
                                                             const SurfaceOptions& o);

// The topologies built last, keyed by the generator's connectivity and the resolved options: fits of
// many bones with one generator (a cohort, a pose series, the demo) and surfaces read back from files
// share one topology instead of building it again (0.1-0.3 s each for two refinement steps). A miss
// builds outside the lock (two threads missing the same key both build; the first inserted wins), so
// a build that runs parallel loops never waits on another thread's build.
struct TopologyKey {
  int nVertices = 0;
  std::vector<std::vector<int>> faces;
  SurfaceOptions options;
  bool operator==(const TopologyKey& b) const {
    const SurfaceOptions &x = options, &y = b.options;
    return nVertices == b.nVertices && x.levels == y.levels && x.k == y.k && x.degree == y.degree &&
           x.grid == y.grid && x.blendInner == y.blendInner && x.blendOuter == y.blendOuter &&
           x.limitDepth == y.limitDepth && x.smoothing == y.smoothing && faces == b.faces;
  }
};

struct TopologyCache {
  std::mutex mutex;
  std::list<std::pair<TopologyKey, std::shared_ptr<const SurfaceTopology>>> entries;  // most recent first
  std::size_t capacity = kSurfaceTopologyCacheCapacity;
};

TopologyCache& topologyCache() {
  static TopologyCache cache;
  return cache;
}

}  // namespace

void setSurfaceTopologyCacheCapacity(std::size_t entries) {
  TopologyCache& c = topologyCache();
  std::lock_guard<std::mutex> lock(c.mutex);
  c.capacity = entries;
  while (c.entries.size() > c.capacity) c.entries.pop_back();
}

std::shared_ptr<const SurfaceTopology> buildSurfaceTopology(const PolyhedronTopology& generator,
                                                            const SurfaceOptions& options) {
  const SurfaceOptions o = resolveOptions(options);
  TopologyCache& c = topologyCache();
  TopologyKey key{generator.nVertices(), generator.faces(), o};
  // The kept topology of `key` (moved to the front), or none. Call with the lock held.
  auto find = [&]() -> std::shared_ptr<const SurfaceTopology> {
    for (auto it = c.entries.begin(); it != c.entries.end(); ++it)
      if (it->first == key) {
        c.entries.splice(c.entries.begin(), c.entries, it);
        return it->second;
      }
    return nullptr;
  };
  {
    std::lock_guard<std::mutex> lock(c.mutex);
    if (auto kept = find()) return kept;
  }
  // Never under the lock: the build's parallel loops may run another task that builds a topology.
  std::shared_ptr<const SurfaceTopology> built = buildTopologyUncached(generator, o);
  std::lock_guard<std::mutex> lock(c.mutex);
  if (auto kept = find()) return kept;  // another thread was first
  if (c.capacity == 0) return built;
  c.entries.emplace_front(std::move(key), built);
  while (c.entries.size() > c.capacity) c.entries.pop_back();
  return built;
}

namespace {

std::shared_ptr<const SurfaceTopology> buildTopologyUncached(const PolyhedronTopology& generator,
                                                             const SurfaceOptions& o) {
  SubdivisionStep refined = catmullClark(generator, o.levels);
  BlendFunction blend(o.k, o.blendInner, o.blendOuter);
  ChartAtlas atlas(refined.topology, blend);
  auto topo = std::make_shared<SurfaceTopology>(
      SurfaceTopology{o, generator, refined.topology, std::move(refined.matrix), std::move(atlas), {}, {}, {}});

  const PolyhedronTopology& M = topo->manifold;
  const LimitSamples samples = sampleLimitSurface(M, o.limitDepth);
  std::vector<std::vector<int>> sitesInQuad(M.nFaces());
  for (int r = 0; r < static_cast<int>(samples.sites.size()); ++r)
    sitesInQuad[samples.sites[r].quad].push_back(r);

  const int m = o.grid, nc = m * m;
  const BSplineBasis1D basis(o.degree, m);
  const Eigen::MatrixXd TP = controlGridThinPlate(m);
  const int nCharts = topo->atlas.nCharts();
  topo->patchOperator.resize(nCharts);
  topo->patchColumns.resize(nCharts);
  topo->patchBlockColumn.resize(nCharts);
  const double fitRadius = 1.0;

  tbb::parallel_for(0, nCharts, [&](int v) {
    const ChartInfo& info = topo->atlas.chart(v);
    std::vector<std::pair<Complex, int>> rows;  // chart coordinate, sample row
    for (int j = 0; j < info.valence; ++j) {
      const int q = info.quads[j];
      for (int r : sitesInQuad[q]) {
        const Complex w = topo->atlas.toChart(samples.sites[r], info.corners[j]);
        if (absFast(w) < fitRadius) rows.emplace_back(w, r);
      }
    }
    // Columns: manifold vertices the samples depend on (each once: a per-thread stamp, then a sort of
    // the few distinct ones, instead of sorting every sample's stencil entries).
    thread_local std::vector<int> stamp;
    thread_local int stampValue = 0;
    if (stamp.size() < static_cast<std::size_t>(M.nVertices())) {
      stamp.assign(static_cast<std::size_t>(M.nVertices()), 0);
      stampValue = 0;
    }
    ++stampValue;
    std::vector<int> cols;
    for (const auto& [w, r] : rows)
      for (SparseMatrix::InnerIterator it(samples.weights, r); it; ++it) {
        int& st = stamp[static_cast<std::size_t>(it.col())];
        if (st == stampValue) continue;
        st = stampValue;
        cols.push_back(static_cast<int>(it.col()));
      }
    std::sort(cols.begin(), cols.end());
    const int ns = static_cast<int>(rows.size());
    Eigen::MatrixXd A = Eigen::MatrixXd::Zero(ns, nc);
    Eigen::MatrixXd L = Eigen::MatrixXd::Zero(ns, static_cast<Eigen::Index>(cols.size()));
    double Nu[kMaxDegree + 1], Nv[kMaxDegree + 1];
    for (int i = 0; i < ns; ++i) {
      const Complex w = rows[i].first;
      const int iu = basis.evaluate(w.real(), Nu);
      const int iv = basis.evaluate(w.imag(), Nv);
      for (int a = 0; a <= o.degree; ++a)
        for (int b = 0; b <= o.degree; ++b) A(i, (iu + a) * m + iv + b) = Nu[a] * Nv[b];
      for (SparseMatrix::InnerIterator it(samples.weights, rows[i].second); it; ++it) {
        const auto c = std::lower_bound(cols.begin(), cols.end(), static_cast<int>(it.col())) - cols.begin();
        L(i, c) = it.value();
      }
    }
    const double lambda = std::max(o.smoothing, 1e-12) * std::max(1, ns) / nc;
    Eigen::MatrixXd N = A.transpose() * A + lambda * TP;
    topo->patchOperator[v] = N.ldlt().solve(A.transpose() * L);
    const Eigen::MatrixXd& F = topo->patchOperator[v];
    const int spans = m - o.degree;
    std::vector<char>& inBlock = topo->patchBlockColumn[v];
    inBlock.assign(static_cast<std::size_t>(spans * spans) * cols.size(), 0);
    for (int iu = 0; iu < spans; ++iu)
      for (int iv = 0; iv < spans; ++iv)
        for (std::size_t c = 0; c < cols.size(); ++c) {
          bool any = false;
          for (int a = 0; a <= o.degree; ++a)
            for (int b = 0; b <= o.degree; ++b) any = any || F((iu + a) * m + iv + b, static_cast<Eigen::Index>(c)) != 0.0;
          inBlock[static_cast<std::size_t>(iu * spans + iv) * cols.size() + c] = any;
        }
    topo->patchColumns[v] = std::move(cols);
  });
  return topo;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Surface

ManifoldSurface ManifoldSurface::fromGenerator(const Polyhedron& generator, const SurfaceOptions& options) {
  auto topo = buildSurfaceTopology(generator.topology, options);
  Eigen::MatrixX3d Vm = topo->refinement * generator.positions;
  ManifoldSurface s(topo, generator.positions, Vm, ControlPoints::Zero(topo->nControlPoints(), 3));
  s.controlPoints_ = s.defaultControlPoints(Vm);
  return s;
}

ManifoldSurface::ManifoldSurface(std::shared_ptr<const SurfaceTopology> topology,
                                 Eigen::MatrixX3d generatorPositions, Eigen::MatrixX3d manifoldPositions,
                                 ControlPoints controlPoints)
    : topology_(std::move(topology)),
      generatorPositions_(std::move(generatorPositions)),
      manifoldPositions_(std::move(manifoldPositions)),
      controlPoints_(std::move(controlPoints)) {
  if (!topology_) CARPUS_THROW_INPUT("surface: no topology");
  if (generatorPositions_.rows() != topology_->generator.nVertices())
    CARPUS_THROW_INPUT("surface: ", generatorPositions_.rows(), " generator positions for ",
                       topology_->generator.nVertices(), " generator vertices");
  if (manifoldPositions_.rows() != topology_->manifold.nVertices())
    CARPUS_THROW_INPUT("surface: ", manifoldPositions_.rows(), " manifold positions for ",
                       topology_->manifold.nVertices(), " manifold vertices");
  if (controlPoints_.rows() != topology_->nControlPoints())
    CARPUS_THROW_INPUT("surface: ", controlPoints_.rows(), " control points, expected ",
                       topology_->nControlPoints(), " (", nCharts(), " charts x ",
                       topology_->nControlPerPatch(), ")");
}

void ManifoldSurface::setGeneratorPositions(const Eigen::MatrixX3d& V) {
  if (V.rows() != topology_->generator.nVertices())
    CARPUS_THROW_INPUT("surface: ", V.rows(), " generator positions for ", topology_->generator.nVertices(), " vertices");
  generatorPositions_ = V;
  setManifoldPositions(topology_->refinement * V);
}

void ManifoldSurface::setManifoldPositions(const Eigen::MatrixX3d& V) {
  if (V.rows() != topology_->manifold.nVertices())
    CARPUS_THROW_INPUT("surface: ", V.rows(), " manifold positions for ", topology_->manifold.nVertices(), " vertices");
  manifoldPositions_ = V;
  controlPoints_ = defaultControlPoints(V);
}

void ManifoldSurface::setControlPoints(const ControlPoints& G) {
  if (G.rows() != topology_->nControlPoints())
    CARPUS_THROW_INPUT("surface: ", G.rows(), " control points, expected ", topology_->nControlPoints());
  if (!G.allFinite()) CARPUS_THROW_INPUT("surface: control points must be finite");
  controlPoints_ = G;
}

ControlPoints ManifoldSurface::defaultControlPoints(const Eigen::MatrixX3d& V) const {
  const int nc = topology_->nControlPerPatch();
  ControlPoints G(topology_->nControlPoints(), 3);
  for (int v = 0; v < nCharts(); ++v) {
    const auto& cols = topology_->patchColumns[v];
    Eigen::MatrixX3d local(cols.size(), 3);
    for (std::size_t c = 0; c < cols.size(); ++c) local.row(c) = V.row(cols[c]);
    G.middleRows(static_cast<Eigen::Index>(v) * nc, nc) = topology_->patchOperator[v] * local;
  }
  return G;
}

namespace {

// Four doubles in one vector (GCC's vector extension): one AVX register. Used by the AVX2 build only:
// in the baseline one a vector takes two SSE registers, and the evaluation ran 2.8x slower.
typedef double V4 __attribute__((vector_size(32)));

// The control point (x, y, z) at g in lanes 0-2. `more`: another control point follows in the same
// row, so the four doubles from g can be read at once (lane 3 then holds its x); otherwise the read ends
// at g's z (the four doubles before it, shifted; g - 1 is the previous point's z) or, when g is a row's
// only point, the three are read alone.
[[gnu::always_inline]] inline void loadPoint(const double* g, bool more, bool previous, V4& v) {
  if (more) {
    __builtin_memcpy(&v, g, sizeof v);
  } else if (previous) {
    V4 t;
    __builtin_memcpy(&t, g - 1, sizeof t);
    v = __builtin_shufflevector(t, t, 1, 2, 3, 3);
  } else {
    v = V4{g[0], g[1], g[2], 0.0};
  }
}

// Two doubles in one vector, and two ints.
typedef double V2 __attribute__((vector_size(16)));
typedef int V2i __attribute__((vector_size(8)));

// The uniform cubic basis (BSplineBasis1D::evaluateT<3>) at u and at v at once, u in lane 0 and v in
// lane 1: each lane does exactly the scalar operations, so the values are the same bits.
template <int ORDER>
[[gnu::always_inline]] inline void cubicBasisPair(const BSplineBasis1D& basis, double u, double v, double* Nu,
                                                  double* Nv, double* dNu, double* dNv, double* ddNu, double* ddNv,
                                                  int& iu, int& iv) {
  const V2 uv{u, v};
  const V2 lo{-1.0, -1.0}, hi{1.0, 1.0};
  const V2 c = uv < lo ? lo : (hi < uv ? hi : uv);  // std::clamp(u, -1.0, 1.0), NaN passed through
  const double ih = basis.ih;
  const V2 y = (c + 1.0) * ih;
  const V2i last = V2i{basis.nControl - 3 - 1, basis.nControl - 3 - 1};
  const V2i t = __builtin_convertvector(y, V2i);  // truncation, as static_cast<int>
  const V2i span = t < last ? t : last;          // std::min(nSpans - 1, t)
  iu = span[0];
  iv = span[1];
  const V2 x = y - __builtin_convertvector(span, V2);
  const V2 x2 = x * x, x3 = x2 * x, omx = 1.0 - x;
  constexpr double sixth = 1.0 / 6.0;
  const V2 N[4] = {omx * omx * omx * sixth, (3 * x3 - 6 * x2 + 4) * sixth, (-3 * x3 + 3 * x2 + 3 * x + 1) * sixth,
                   x3 * sixth};
  for (int a = 0; a < 4; ++a) {
    Nu[a] = N[a][0];
    Nv[a] = N[a][1];
  }
  if (ORDER >= 1) {
    const V2 dN[4] = {-0.5 * omx * omx * ih, (1.5 * x2 - 2 * x) * ih, (-1.5 * x2 + x + 0.5) * ih, 0.5 * x2 * ih};
    for (int a = 0; a < 4; ++a) {
      dNu[a] = dN[a][0];
      dNv[a] = dN[a][1];
    }
  }
  if (ORDER >= 2) {
    const double ih2 = ih * ih;
    const V2 ddN[4] = {omx * ih2, (3 * x - 2) * ih2, (1 - 3 * x) * ih2, x * ih2};
    for (int a = 0; a < 4; ++a) {
      ddNu[a] = ddN[a][0];
      ddNv[a] = ddN[a][1];
    }
  }
}

// BlendFunction::evaluate (with its derivatives up to ORDER; value() for ORDER 0) of the C^2 blend
// (k = 2) at four radii at once: each lane does the scalar operations of its branch, in their order, so
// the values are the same bits; the lanes outside (r0, r1) take 1 or 0 and zero derivatives, as there.
template <int ORDER>
[[gnu::always_inline]] inline void blendC2Lanes(const BlendFunction& blend, const V4& r, V4& b, V4& d1, V4& d2) {
  const double r0 = blend.r0(), r1 = blend.r1();
  const V4 zero{0.0, 0.0, 0.0, 0.0}, one{1.0, 1.0, 1.0, 1.0};
  const V4 x = (r - r0) / (r1 - r0);
  const V4 y = 1.0 - x;
  // valueAt(x): h at the nearer end, b = 1 - h(x) = h(1 - x).
  const V4 half{0.5, 0.5, 0.5, 0.5};
  const V4 yv = x < half ? x : 1.0 - x;
  const V4 v = (((6.0 * yv - 15.0) * yv + 10.0) * yv) * yv * yv;
  const V4 inside = x < half ? 1.0 - v : v;
  // r <= r0: 1; r >= r1: 0 (a NaN r falls through to the formula, as in the scalar code).
  const auto low = r <= r0, high = r >= r1;
  b = low ? one : (high ? zero : inside);
  d1 = zero;
  d2 = zero;
  if (ORDER >= 1) {
    const double c = blend.derivativeConstant(), iw = blend.inverseWidth();
    // The scalar loop's x^(k-1) and (1-x)^(k-1) for k = 2: 1 * x and 1 * y, exactly x and y.
    const V4 g1 = -c * (x * x) * (y * y) * iw;
    d1 = low ? zero : (high ? zero : g1);
    if (ORDER >= 2) {
      const V4 g2 = -c * 2 * (x * y) * (1.0 - 2.0 * x) * (iw * iw);
      d2 = low ? zero : (high ? zero : g2);
    }
  }
}

// The vector type of an evaluation build, its zero and its (x, y, z) as an Eigen vector.
template <bool Wide>
using EvalVec = std::conditional_t<Wide, V4, Eigen::Vector3d>;
[[gnu::always_inline]] inline void setZero(Eigen::Vector3d& v) { v.setZero(); }
[[gnu::always_inline]] inline void setZero(V4& v) { v = V4{0.0, 0.0, 0.0, 0.0}; }
[[gnu::always_inline]] inline Eigen::Vector3d toVector3(const Eigen::Vector3d& v) { return v; }
[[gnu::always_inline]] inline Eigen::Vector3d toVector3(const V4& v) { return Eigen::Vector3d(v[0], v[1], v[2]); }

// Tensor-product sum of one patch: sum_a sum_b Nu[a] Nv[b] G[(iu + a) m + iv + b] (row-major xyz).
// P is the degree when known at compile time (fully unrolled), or -1.
// Wide: the three coordinates as lanes of one vector (the AVX2 build; evaluatePatchT), the same sums.
template <int P, bool Wide = false>
[[gnu::always_inline]] inline void patchSum(const double* G, int m, int deg, int iu, int iv, const double* Nu,
                                            const double* Nv, double out[3]) {
  const int d = P >= 0 ? P : deg;
  if constexpr (Wide) {
    V4 e{};
    for (int a = 0; a <= d; ++a) {
      const double* row = G + 3 * ((iu + a) * m + iv);
      V4 r{};
      for (int b = 0; b <= d; ++b) {
        V4 g;
        loadPoint(row + 3 * b, b < d, b > 0, g);
        r += Nv[b] * g;
      }
      e += Nu[a] * r;
    }
    out[0] = e[0];
    out[1] = e[1];
    out[2] = e[2];
    return;
  }
  double e0 = 0, e1 = 0, e2 = 0;
  for (int a = 0; a <= d; ++a) {
    const double* row = G + 3 * ((iu + a) * m + iv);
    double r0 = 0, r1 = 0, r2 = 0;
    for (int b = 0; b <= d; ++b) {
      r0 += Nv[b] * row[3 * b];
      r1 += Nv[b] * row[3 * b + 1];
      r2 += Nv[b] * row[3 * b + 2];
    }
    e0 += Nu[a] * r0;
    e1 += Nu[a] * r1;
    e2 += Nu[a] * r2;
  }
  out[0] = e0;
  out[1] = e1;
  out[2] = e2;
}

template <int P, bool Wide>
[[gnu::always_inline]] inline Eigen::Vector3d positionImpl(const SurfaceTopology& topo, const ControlPoints& CP,
                                                           const SurfacePoint& p) {
  const ChartAtlas& atlas = topo.atlas;
  const int m = topo.options.grid, deg = topo.options.degree;
  const BSplineBasis1D basis(deg, m);
  const BlendFunction& blend = atlas.blend();
  const double r0 = blend.r0(), r1 = blend.r1();
  double Nu[kMaxDegree + 1], Nv[kMaxDegree + 1];
  // Two passes as in evaluateCoreT: the charts' coordinates and blends, then their patches.
  Complex ws[4];
  double rs[4], bs[4];  // radii, then blends
  int vs[4], nAct = 0;
  for (int k = 0; k < 4; ++k) {
    const CornerMap& c = atlas.corner(p.quad, k);
    const Complex z = c.cornerCoordinate(p.s, p.t);
    if (abs2(z) >= c.supportRadiusZ * c.supportRadiusZ) continue;
    ws[nAct] = c.chartCoordinate(z);
    rs[nAct] = absFast(ws[nAct]);
    vs[nAct] = c.vertex;
    if (rs[nAct] >= r1) continue;
    ++nAct;
  }
  for (int i = 0; i < nAct; ++i) bs[i] = rs[i] <= r0 ? 1.0 : blend.value(rs[i]);
  double n0 = 0, n1 = 0, n2 = 0, den = 0;
  for (int i = 0; i < nAct; ++i) {
    const Complex w = ws[i];
    const double b = bs[i];
    int iu, iv;
    if constexpr (Wide && P == 3) {
      cubicBasisPair<0>(basis, w.real(), w.imag(), Nu, Nv, nullptr, nullptr, nullptr, nullptr, iu, iv);
    } else {
      iu = basis.evaluateT<P>(w.real(), Nu);
      iv = basis.evaluateT<P>(w.imag(), Nv);
    }
    double e[3];
    patchSum<P, Wide>(CP.data() + 3 * (static_cast<std::size_t>(vs[i]) * m * m), m, deg, iu, iv, Nu, Nv, e);
    n0 += b * e[0];
    n1 += b * e[1];
    n2 += b * e[2];
    den += b;
  }
  return Eigen::Vector3d(n0, n1, n2) / den;
}

// position() built twice, as the evaluation below (the same bits).
template <int P>
[[gnu::noinline]] Eigen::Vector3d positionBaseline(const SurfaceTopology& topo, const ControlPoints& CP,
                                                   const SurfacePoint& p) {
  return positionImpl<P, false>(topo, CP, p);
}
#if CARPUS_AVX2_DISPATCH
template <int P>
[[gnu::noinline, gnu::target("avx2")]] Eigen::Vector3d positionAvx2(const SurfaceTopology& topo,
                                                                    const ControlPoints& CP, const SurfacePoint& p) {
  return positionImpl<P, true>(topo, CP, p);
}
#endif
std::atomic<bool>& avx2Flag();

template <int P>
Eigen::Vector3d positionDispatch(const SurfaceTopology& topo, const ControlPoints& CP, const SurfacePoint& p) {
#if CARPUS_AVX2_DISPATCH
  if (avx2Flag().load(std::memory_order_relaxed)) return positionAvx2<P>(topo, CP, p);
#endif
  return positionBaseline<P>(topo, CP, p);
}

}  // namespace

Eigen::Vector3d ManifoldSurface::position(const SurfacePoint& p) const {
  if (topology_->options.degree == 3) return positionDispatch<3>(*topology_, controlPoints_, p);
  return positionDispatch<-1>(*topology_, controlPoints_, p);
}

namespace {

// A patch's value and derivatives: Eigen vectors (the baseline build) or V4 (the AVX2 build, below).
template <typename Vec>
struct PatchValueT {
  Vec E, Eu, Ev, Euu, Euv, Evv;
};
using PatchValue = PatchValueT<Eigen::Vector3d>;

}  // namespace

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"  // the basis arrays are filled by evaluate()
// One patch and its derivatives up to ORDER at w. P is the degree when known at compile time, or -1.
// Wide: the coordinates as the lanes of one vector (loadPoint), for the AVX2 build; otherwise scalar
// (the baseline build, where the vectors would take two SSE registers each and run 2.8x slower). Both
// do the same sums in the same order: the same bits.
template <int P, int ORDER, bool Wide>
[[gnu::always_inline]] static inline PatchValueT<EvalVec<Wide>> evaluatePatchT(const ControlPoints& CP, int chart, int deg, int m, Complex w) {
  const int d = P >= 0 ? P : deg;
  const BSplineBasis1D basis(deg, m);
  double Nu[kMaxDegree + 1], Nv[kMaxDegree + 1], dNu[kMaxDegree + 1], dNv[kMaxDegree + 1], ddNu[kMaxDegree + 1],
      ddNv[kMaxDegree + 1];
  int iu, iv;
  if constexpr (Wide && P == 3) {
    cubicBasisPair<ORDER>(basis, w.real(), w.imag(), Nu, Nv, dNu, dNv, ddNu, ddNv, iu, iv);
  } else {
    iu = basis.evaluateT<P>(w.real(), Nu, ORDER >= 1 ? dNu : nullptr, ORDER >= 2 ? ddNu : nullptr);
    iv = basis.evaluateT<P>(w.imag(), Nv, ORDER >= 1 ? dNv : nullptr, ORDER >= 2 ? ddNv : nullptr);
  }
  const double* G = CP.data() + 3 * (static_cast<std::size_t>(chart) * m * m);
  PatchValueT<EvalVec<Wide>> Pv;
  if constexpr (!Wide) {
    double E[3] = {0, 0, 0}, Eu[3] = {0, 0, 0}, Ev[3] = {0, 0, 0}, Euu[3] = {0, 0, 0}, Euv[3] = {0, 0, 0},
           Evv[3] = {0, 0, 0};
    for (int a = 0; a <= d; ++a) {
      const double* row = G + 3 * ((iu + a) * m + iv);
      double r0[3] = {0, 0, 0}, r1[3] = {0, 0, 0}, r2[3] = {0, 0, 0};
      for (int b = 0; b <= d; ++b)
        for (int c = 0; c < 3; ++c) {
          const double g = row[3 * b + c];
          r0[c] += Nv[b] * g;
          if (ORDER >= 1) r1[c] += dNv[b] * g;
          if (ORDER >= 2) r2[c] += ddNv[b] * g;
        }
      for (int c = 0; c < 3; ++c) {
        E[c] += Nu[a] * r0[c];
        if (ORDER >= 1) {
          Eu[c] += dNu[a] * r0[c];
          Ev[c] += Nu[a] * r1[c];
        }
        if (ORDER >= 2) {
          Euu[c] += ddNu[a] * r0[c];
          Euv[c] += dNu[a] * r1[c];
          Evv[c] += Nu[a] * r2[c];
        }
      }
    }
    Pv.E = Eigen::Vector3d(E[0], E[1], E[2]);
    Pv.Eu = Eigen::Vector3d(Eu[0], Eu[1], Eu[2]);
    Pv.Ev = Eigen::Vector3d(Ev[0], Ev[1], Ev[2]);
    Pv.Euu = Eigen::Vector3d(Euu[0], Euu[1], Euu[2]);
    Pv.Euv = Eigen::Vector3d(Euv[0], Euv[1], Euv[2]);
    Pv.Evv = Eigen::Vector3d(Evv[0], Evv[1], Evv[2]);
    return Pv;
  } else {
    // One control point (x, y, z) per vector of four lanes (the fourth ignored): lane c does exactly the
    // scalar sums r[c] += N[b] g[c], then E[c] += N[a] r[c], in the same order, so the results keep their
    // bits, while the AVX2 build does the three coordinates in one instruction.
    V4 E{}, Eu{}, Ev{}, Euu{}, Euv{}, Evv{};
    for (int a = 0; a <= d; ++a) {
      const double* row = G + 3 * ((iu + a) * m + iv);
      V4 r0{}, r1{}, r2{};
      for (int b = 0; b <= d; ++b) {
        V4 g;
        loadPoint(row + 3 * b, b < d, b > 0, g);
        r0 += Nv[b] * g;
        if (ORDER >= 1) r1 += dNv[b] * g;
        if (ORDER >= 2) r2 += ddNv[b] * g;
      }
      E += Nu[a] * r0;
      if (ORDER >= 1) {
        Eu += dNu[a] * r0;
        Ev += Nu[a] * r1;
      }
      if (ORDER >= 2) {
        Euu += ddNu[a] * r0;
        Euv += dNu[a] * r1;
        Evv += Nu[a] * r2;
      }
    }
    Pv.E = E;
    Pv.Eu = Eu;
    Pv.Ev = Ev;
    Pv.Euu = Euu;
    Pv.Euv = Euv;
    Pv.Evv = Evv;
    return Pv;
  }
}
#pragma GCC diagnostic pop

// Core evaluation with derivatives up to ORDER w.r.t. the quad's (s, t) (baseCorner < 0) or the chart
// coordinates of corner baseCorner. Only the charts whose blend is non-zero at p contribute.
// Inlined into each of its two builds below (the baseline ISA and AVX2).
template <int P, int ORDER, bool Wide>
[[gnu::always_inline]] static inline SurfaceJet evaluateCoreT(const SurfaceTopology& topo, const ControlPoints& CP, const SurfacePoint& p,
                                int baseCorner) {
  const ChartAtlas& atlas = topo.atlas;
  const BlendFunction& blend = atlas.blend();
  const int m = topo.options.grid, deg = topo.options.degree;
  Holo baseH{};
  Complex iA(1, 0), iA2(1, 0), BiA3(0, 0);  // 1 / A, 1 / A^2, B / A^3 for the base chart's A = dw/dzeta, B
  if (baseCorner >= 0) {
    baseH = cornerHolo(atlas.corner(p.quad, baseCorner), p.s, p.t);
    if (ORDER >= 1) {
      iA = 1.0 / baseH.d1;
      iA2 = iA * iA;
      BiA3 = baseH.d2 * iA2 * iA;
    }
  }

  // Two passes: first the chart coordinates and blends of the (up to four) corner charts whose blend
  // is non-zero at p, then their patches. The square roots and blend polynomials of the charts are
  // independent of each other, and in one short loop they overlap instead of each standing at the
  // head of its chart's long chain (the same operations per chart, and the same order of the sums).
  struct Active {
    int k, vertex;
    Holo h;
    double r, b, b1, b2;
  };
  Active act[4];
  int nAct = 0;
  if constexpr (Wide) {
    // The four corners' z, |z|^2 and, for the regular ones (exponent 1), w = rotation z and |w|^2 in
    // the lanes of vectors: per lane cornerCoordinate, abs2 and cornerHolo's complex product (the same
    // operations: the same bits); the rest per active corner as below.
    const CornerMap* cm = &atlas.corner(p.quad, 0);
    V4 ar, ai, br, bi, rr, ri, sup;
    for (int k = 0; k < 4; ++k) {
      ar[k] = cm[k].alpha.real();
      ai[k] = cm[k].alpha.imag();
      br[k] = cm[k].beta.real();
      bi[k] = cm[k].beta.imag();
      rr[k] = cm[k].rotation.real();
      ri[k] = cm[k].rotation.imag();
      sup[k] = cm[k].supportRadiusZ;
    }
    const V4 zr = ar * p.s - ai * p.t + br, zi = ar * p.t + ai * p.s + bi;
    const V4 z2 = zr * zr + zi * zi, sup2 = sup * sup;
    const V4 wr = rr * zr - ri * zi, wi = rr * zi + ri * zr;
    const V4 w2 = wr * wr + wi * wi;
    V4 rad;  // |w| (absFast), all four lanes at once
    for (int k = 0; k < 4; ++k) rad[k] = std::sqrt(w2[k]);
    for (int k = 0; k < 4; ++k) {
      const CornerMap& c = cm[k];
      if (z2[k] >= sup2[k]) continue;
      Active& a = act[nAct];
      a.k = k;
      a.vertex = c.vertex;
      if (k == baseCorner) {
        a.h = baseH;
        a.r = absFast(a.h.w);
      } else if (c.exponent != 1.0) {
        a.h = cornerHoloPower(c, Complex(zr[k], zi[k]));
        a.r = absFast(a.h.w);
      } else {
        a.h.w = Complex(wr[k], wi[k]);
        a.h.d1 = c.rotation * c.alpha;
        a.h.d2 = Complex(0, 0);
        a.r = rad[k];
      }
      if (a.r >= blend.r1()) continue;
      ++nAct;
    }
  } else {
    for (int k = 0; k < 4; ++k) {
      const CornerMap& c = atlas.corner(p.quad, k);
      const Complex z = c.cornerCoordinate(p.s, p.t);
      if (abs2(z) >= c.supportRadiusZ * c.supportRadiusZ) continue;
      Active& a = act[nAct];
      a.k = k;
      a.vertex = c.vertex;
      a.h = k == baseCorner ? baseH : cornerHolo(c, p.s, p.t);
      a.r = absFast(a.h.w);
      if (a.r >= blend.r1()) continue;
      ++nAct;
    }
  }
  if constexpr (Wide) {
    if (blend.k() == 2) {
      // The default C^2 blend of the (up to four) active charts in the lanes of one vector.
      V4 r{};
      for (int i = 0; i < nAct; ++i) r[i] = act[i].r;
      V4 b, b1, b2;
      blendC2Lanes<ORDER>(blend, r, b, b1, b2);
      for (int i = 0; i < nAct; ++i) {
        act[i].b = b[i];
        act[i].b1 = b1[i];
        act[i].b2 = b2[i];
      }
    }
  }
  if (!Wide || blend.k() != 2) {
    for (int i = 0; i < nAct; ++i) {
      Active& a = act[i];
      a.b1 = 0;
      a.b2 = 0;
      a.b = blend.evaluate(a.r, ORDER >= 1 ? &a.b1 : nullptr, ORDER >= 2 ? &a.b2 : nullptr);
    }
  }
  using Vec = EvalVec<Wide>;
  PatchValueT<Vec> pv[4];
  for (int i = 0; i < nAct; ++i)
    if (act[i].b != 0.0) pv[i] = evaluatePatchT<P, ORDER, Wide>(CP, act[i].vertex, deg, m, act[i].h.w);

  // The AVX2 build, second order: the charts' w derivatives in the base coordinates, their blends'
  // gradients and Hessians and the blends' chain rule, one chart per lane (each lane the scalar
  // operations of the loop below, selecting its branch's result: the same bits).
  [[maybe_unused]] V4 d1r{}, d1i{}, d2r{}, d2i{}, lcx, lcy, lcxx, lcxy, lcyy;
  if constexpr (Wide && ORDER == 2) {
    V4 wu{}, wv{}, r{}, b1{}, b2{};
    typedef long long V4m __attribute__((vector_size(32)));
    V4m isBase{};
    for (int i = 0; i < nAct; ++i) {
      d1r[i] = act[i].h.d1.real();
      d1i[i] = act[i].h.d1.imag();
      d2r[i] = act[i].h.d2.real();
      d2i[i] = act[i].h.d2.imag();
      wu[i] = act[i].h.w.real();
      wv[i] = act[i].h.w.imag();
      r[i] = act[i].r;
      b1[i] = act[i].b1;
      b2[i] = act[i].b2;
      isBase[i] = act[i].k == baseCorner ? -1 : 0;
    }
    const V4 zero{0.0, 0.0, 0.0, 0.0}, one{1.0, 1.0, 1.0, 1.0};
    if (baseCorner >= 0) {
      // d1 = h.d1 iA, d2 = h.d2 iA2 - h.d1 BiA3 (complex products: re = a.re b.re - a.im b.im,
      // im = a.re b.im + a.im b.re); the base corner's own chart: d1 = 1, d2 = 0.
      const V4 t1r = d1r * iA.real() - d1i * iA.imag(), t1i = d1r * iA.imag() + d1i * iA.real();
      const V4 p2r = d2r * iA2.real() - d2i * iA2.imag(), p2i = d2r * iA2.imag() + d2i * iA2.real();
      const V4 p1r = d1r * BiA3.real() - d1i * BiA3.imag(), p1i = d1r * BiA3.imag() + d1i * BiA3.real();
      const V4 t2r = p2r - p1r, t2i = p2i - p1i;
      d1r = isBase ? one : t1r;
      d1i = isBase ? zero : t1i;
      d2r = isBase ? zero : t2r;
      d2i = isBase ? zero : t2i;
    }
    // Blend b(|w|): gradient and Hessian in (u, v), zero unless r > 0 and b' or b'' is non-zero.
    const V4 ir = 1.0 / r, cu = wu * ir, cv = wv * ir;
    const V4 t = b1 * ir;
    const auto grad = (r > 0.0) & ((b1 != 0.0) | (b2 != 0.0));
    const V4 bu = grad ? b1 * cu : zero, bv = grad ? b1 * cv : zero;
    const V4 buu = grad ? b2 * cu * cu + t * cv * cv : zero, buv = grad ? (b2 - t) * cu * cv : zero;
    const V4 bvv = grad ? b2 * cv * cv + t * cu * cu : zero;
    const Chain<V4> full = chainFull<V4, V4>(d1r, d1i, d2r, d2i, bu, bv, buu, buv, bvv);
    const Chain<V4> affine = chainAffine<V4, V4>(d1r, d1i, bu, bv, buu, buv, bvv);
    const auto isAffine = (d2r == 0.0) & (d2i == 0.0);
    lcx = isBase ? bu : (isAffine ? affine.x : full.x);
    lcy = isBase ? bv : (isAffine ? affine.y : full.y);
    lcxx = isBase ? buu : (isAffine ? affine.xx : full.xx);
    lcxy = isBase ? buv : (isAffine ? affine.xy : full.xy);
    lcyy = isBase ? bvv : (isAffine ? affine.yy : full.yy);
  }

  Vec N;
  setZero(N);
  Vec Nx = N, Ny = N, Nxx = N, Nxy = N, Nyy = N;
  double D = 0, Dx = 0, Dy = 0, Dxx = 0, Dxy = 0, Dyy = 0;
  for (int i = 0; i < nAct; ++i) {
    const int k = act[i].k;
    Holo h = act[i].h;
    const double r = act[i].r, b = act[i].b, b1 = act[i].b1, b2 = act[i].b2;
    if (b == 0.0) continue;
    const PatchValueT<Vec>& Pv = pv[i];
    // Derivatives of w w.r.t. the base coordinate (the AVX2 build's second order: from the lanes).
    if constexpr (Wide && ORDER == 2) {
      h.d1 = Complex(d1r[i], d1i[i]);
      h.d2 = Complex(d2r[i], d2i[i]);
    } else if (baseCorner == k) {
      h.d1 = Complex(1, 0);
      h.d2 = Complex(0, 0);
    } else if (baseCorner >= 0 && ORDER >= 1) {
      const Complex d1 = h.d1 * iA;
      const Complex d2 = h.d2 * iA2 - h.d1 * BiA3;
      h.d1 = d1;
      h.d2 = d2;
    }
    N += b * Pv.E;
    D += b;
    if (ORDER == 0) continue;
    // The blend's chain rule: from the lanes, or per chart from its gradient and Hessian in (u, v).
    Chain<double> cb;
    if constexpr (Wide && ORDER == 2) {
      cb = Chain<double>{lcx[i], lcy[i], lcxx[i], lcxy[i], lcyy[i]};
    } else {
      double bu = 0, bv = 0, buu = 0, buv = 0, bvv = 0;
      if (r > 0 && (b1 != 0 || b2 != 0)) {
        const double u = h.w.real(), v = h.w.imag();
        const double ir = 1.0 / r, cu = u * ir, cv = v * ir;  // unit radial direction
        bu = b1 * cu;
        bv = b1 * cv;
        if (ORDER >= 2) {
          const double t = b1 * ir;  // b'(r) / r: the tangential curvature term
          buu = b2 * cu * cu + t * cv * cv;
          buv = (b2 - t) * cu * cv;
          bvv = b2 * cv * cv + t * cu * cu;
        }
      }
      if (ORDER == 1) {
        const double ax = h.d1.real(), ay = h.d1.imag();
        const double bx = -ay, by = ax;
        const double cbx = bu * ax + bv * ay, cby = bu * bx + bv * by;
        Nx += cbx * Pv.E + b * (Pv.Eu * ax + Pv.Ev * ay);
        Ny += cby * Pv.E + b * (Pv.Eu * bx + Pv.Ev * by);
        Dx += cbx;
        Dy += cby;
        continue;
      }
      if (k == baseCorner)  // derivatives already w.r.t. the base coordinates
        cb = Chain<double>{bu, bv, buu, buv, bvv};
      else if (h.d2.real() == 0.0 && h.d2.imag() == 0.0)  // w affine in the base coordinates
        cb = chainRuleAffine<double>(h, bu, bv, buu, buv, bvv);
      else
        cb = chainRule<double>(h, bu, bv, buu, buv, bvv);
    }
    Chain<Vec> ce;
    if (k == baseCorner)
      ce = Chain<Vec>{Pv.Eu, Pv.Ev, Pv.Euu, Pv.Euv, Pv.Evv};
    else if (h.d2.real() == 0.0 && h.d2.imag() == 0.0)
      ce = chainRuleAffine<Vec>(h, Pv.Eu, Pv.Ev, Pv.Euu, Pv.Euv, Pv.Evv);
    else
      ce = chainRule<Vec>(h, Pv.Eu, Pv.Ev, Pv.Euu, Pv.Euv, Pv.Evv);
    Nx += cb.x * Pv.E + b * ce.x;
    Ny += cb.y * Pv.E + b * ce.y;
    Dx += cb.x;
    Dy += cb.y;
    Nxx += cb.xx * Pv.E + 2 * cb.x * ce.x + b * ce.xx;
    Nxy += cb.xy * Pv.E + cb.x * ce.y + cb.y * ce.x + b * ce.xy;
    Nyy += cb.yy * Pv.E + 2 * cb.y * ce.y + b * ce.yy;
    Dxx += cb.xx;
    Dxy += cb.xy;
    Dyy += cb.yy;
  }
  // The quotient N / D and its derivatives (the same expressions in both builds).
  SurfaceJet J;
  const double iD = 1.0 / D;
  const Vec S = N * iD;
  J.position = toVector3(S);
  if (ORDER >= 1) {
    const Vec Su = (Nx - S * Dx) * iD, Sv = (Ny - S * Dy) * iD;
    J.du = toVector3(Su);
    J.dv = toVector3(Sv);
    if (ORDER >= 2) {
      J.duu = toVector3((Nxx - 2 * Su * Dx - S * Dxx) * iD);
      J.duv = toVector3((Nxy - Su * Dy - Sv * Dx - S * Dxy) * iD);
      J.dvv = toVector3((Nyy - 2 * Sv * Dy - S * Dyy) * iD);
    }
  }
  return J;
}

// The evaluation built twice: for the baseline ISA, and on x86-64 for AVX2 (without FMA, which is a
// separate extension: every sum and product is rounded exactly as in the baseline build, so the two
// give the same bits, `ManifoldSurface.Avx2EvaluationGivesTheBaselineBits`), chosen once per process
// by the CPU. The wider registers take 8% off a second-order evaluation (docs/benchmarks.md,
// twenty-fifth session).
template <int P, int ORDER>
[[gnu::noinline]] static SurfaceJet evaluateBaseline(const SurfaceTopology& topo, const ControlPoints& CP,
                                                     const SurfacePoint& p, int baseCorner) {
  return evaluateCoreT<P, ORDER, false>(topo, CP, p, baseCorner);
}

#if CARPUS_AVX2_DISPATCH
template <int P, int ORDER>
[[gnu::noinline, gnu::target("avx2")]] static SurfaceJet evaluateAvx2(const SurfaceTopology& topo,
                                                                      const ControlPoints& CP, const SurfacePoint& p,
                                                                      int baseCorner) {
  return evaluateCoreT<P, ORDER, true>(topo, CP, p, baseCorner);
}
#endif

bool detail::avx2EvaluationSupported() {
#if CARPUS_AVX2_DISPATCH
  __builtin_cpu_init();  // needed where this runs before the static constructors (GCC's manual)
  return __builtin_cpu_supports("avx2") != 0;
#else
  return false;
#endif
}

namespace {
std::atomic<bool>& avx2Flag() {
  static std::atomic<bool> flag{detail::avx2EvaluationSupported()};
  return flag;
}
}  // namespace

bool detail::useAvx2Evaluation(bool on) {
  const bool used = on && avx2EvaluationSupported();
  avx2Flag().store(used, std::memory_order_relaxed);
  return used;
}

bool detail::avx2EvaluationInUse() { return avx2Flag().load(std::memory_order_relaxed); }

template <int P, int ORDER>
static inline SurfaceJet evaluateDispatch(const SurfaceTopology& topo, const ControlPoints& CP, const SurfacePoint& p,
                                          int baseCorner) {
#if CARPUS_AVX2_DISPATCH
  if (avx2Flag().load(std::memory_order_relaxed)) return evaluateAvx2<P, ORDER>(topo, CP, p, baseCorner);
#endif
  return evaluateBaseline<P, ORDER>(topo, CP, p, baseCorner);
}

static SurfaceJet evaluateCore(const SurfaceTopology& topo, const ControlPoints& CP, const SurfacePoint& p,
                               int baseCorner, int order) {
  const bool cubic = topo.options.degree == 3;
  if (order <= 0)
    return cubic ? evaluateDispatch<3, 0>(topo, CP, p, baseCorner) : evaluateDispatch<-1, 0>(topo, CP, p, baseCorner);
  if (order == 1)
    return cubic ? evaluateDispatch<3, 1>(topo, CP, p, baseCorner) : evaluateDispatch<-1, 1>(topo, CP, p, baseCorner);
  return cubic ? evaluateDispatch<3, 2>(topo, CP, p, baseCorner) : evaluateDispatch<-1, 2>(topo, CP, p, baseCorner);
}

SurfaceJet ManifoldSurface::evaluate(const SurfacePoint& p, int order) const {
  return evaluateCore(*topology_, controlPoints_, p, -1, order);
}

SurfaceJet ManifoldSurface::evaluateInChart(const SurfacePoint& p, int corner, int order) const {
  return evaluateCore(*topology_, controlPoints_, p, corner, order);
}

Eigen::Vector3d ManifoldSurface::normal(const SurfacePoint& p) const {
  const SurfaceJet J = evaluateInChart(p, nearestCorner(p), 1);
  const Eigen::Vector3d n = J.du.cross(J.dv);
  const double len = n.norm();
  return len > 0 ? Eigen::Vector3d(n / len) : Eigen::Vector3d::UnitZ();
}

SurfaceGeometry ManifoldSurface::geometry(const SurfacePoint& p) const {
  const SurfaceJet J = evaluateInChart(p, nearestCorner(p), 2);
  SurfaceGeometry g;
  g.position = J.position;
  Eigen::Vector3d n = J.du.cross(J.dv);
  const double len = n.norm();
  g.normal = len > 0 ? Eigen::Vector3d(n / len) : Eigen::Vector3d::UnitZ();
  Eigen::Matrix2d I, II;
  I << J.du.dot(J.du), J.du.dot(J.dv), J.du.dot(J.dv), J.dv.dot(J.dv);
  II << J.duu.dot(g.normal), J.duv.dot(g.normal), J.duv.dot(g.normal), J.dvv.dot(g.normal);
  // Principal curvatures: generalized eigenproblem II x = lambda I x; k = -lambda (outward normal).
  Eigen::GeneralizedSelfAdjointEigenSolver<Eigen::Matrix2d> es(II, I);
  if (es.info() != Eigen::Success || len == 0) {
    g.k1 = g.k2 = 0;
    g.d1 = J.du.normalized();
    g.d2 = g.normal.cross(g.d1);
    return g;
  }
  // Eigenvalues ascending: lambda0 <= lambda1, so k = -lambda0 is the larger curvature.
  g.k1 = -es.eigenvalues()[0];
  g.k2 = -es.eigenvalues()[1];
  const Eigen::Vector2d x1 = es.eigenvectors().col(0), x2 = es.eigenvectors().col(1);
  g.d1 = (x1[0] * J.du + x1[1] * J.dv).normalized();
  g.d2 = (x2[0] * J.du + x2[1] * J.dv).normalized();
  return g;
}

// ---------------------------------------------------------------------------------------------
// Linear weights

namespace {

// The blend value of each corner's chart at p (0 outside its support), the chart coordinates where
// it is inside, and their sum: chart k's share of S(p) is b[k] / sum.
struct ChartShares {
  double b[4] = {0, 0, 0, 0};
  Complex w[4];
  double sum = 0;
};

ChartShares chartShares(const ChartAtlas& atlas, const SurfacePoint& p) {
  ChartShares out;
  for (int k = 0; k < 4; ++k) {
    const CornerMap& c = atlas.corner(p.quad, k);
    const Complex z = c.cornerCoordinate(p.s, p.t);
    if (abs2(z) >= c.supportRadiusZ * c.supportRadiusZ) continue;
    out.w[k] = c.chartCoordinate(z);
    out.b[k] = atlas.blend().evaluate(absFast(out.w[k]));
    out.sum += out.b[k];
  }
  return out;
}

}  // namespace

SparseWeights ManifoldSurface::controlPointWeights(const SurfacePoint& p) const {
  const ChartAtlas& atlas = topology_->atlas;
  const int m = topology_->options.grid, deg = topology_->options.degree;
  const BSplineBasis1D basis(deg, m);
  double Nu[kMaxDegree + 1], Nv[kMaxDegree + 1];
  const ChartShares sh = chartShares(atlas, p);
  SparseWeights out;
  for (int k = 0; k < 4; ++k) {
    if (!(sh.b[k] > 0)) continue;
    const int chart = atlas.corner(p.quad, k).vertex;
    const double wk = sh.b[k] / sh.sum;
    const int iu = basis.evaluate(sh.w[k].real(), Nu);
    const int iv = basis.evaluate(sh.w[k].imag(), Nv);
    for (int a = 0; a <= deg; ++a)
      for (int b = 0; b <= deg; ++b)
        out.emplace_back(chart * m * m + (iu + a) * m + iv + b, wk * Nu[a] * Nv[b]);
  }
  return out;
}

namespace {

// Dense accumulator with a touched list: sums weights per index without sorting all products.
struct WeightAccumulator {
  std::vector<double> value;
  std::vector<int> touched;
  void reset(std::size_t n) {
    if (value.size() < n) value.assign(n, 0.0);
  }
  void add(int i, double w) {
    if (value[i] == 0.0) touched.push_back(i);
    value[i] += w;
    if (value[i] == 0.0) value[i] = 1e-300;  // keep it marked as touched
  }
  SparseWeights take() {
    std::sort(touched.begin(), touched.end());
    SparseWeights out;
    out.reserve(touched.size());
    for (int i : touched) {
      out.emplace_back(i, value[i] == 1e-300 ? 0.0 : value[i]);
      value[i] = 0.0;
    }
    touched.clear();
    return out;
  }
};

}  // namespace

namespace {

// W columns of a patch operator at a time from column c0 while W fit (column-major, `rows` per column;
// `block` points at the weighted block's first entry in column 0): sum_a Nu[a] sum_b Nv[b]
// F((iu + a) m + iv + b, c), each column's sums in the same order whatever W (the same bits), W
// independent chains instead of one latency-bound chain. Column c is added when inBlock[c] (F has a
// non-zero on the block). Returns the first column not done.
template <int P, int W>
std::size_t contractColumns(std::size_t c0, const double* block, Eigen::Index rows, int m, int deg, const double* Nu,
                            const double* Nv, double wk, const int* cols, const char* inBlock, std::size_t nCols,
                            WeightAccumulator& acc) {
  const int d = P >= 0 ? P : deg;
  const std::size_t stride = static_cast<std::size_t>(rows);
  std::size_t c = c0;
  for (; c + W <= nCols; c += W) {
    const double* f0 = block + c * stride;
    double sum[W] = {};
    for (int a = 0; a <= d; ++a) {
      const double* f = f0 + a * m;
      double row[W] = {};
      for (int b = 0; b <= d; ++b) {
        const double nv = Nv[b];
        for (int j = 0; j < W; ++j) row[j] += nv * f[j * stride + b];
      }
      for (int j = 0; j < W; ++j) sum[j] += Nu[a] * row[j];
    }
    for (int j = 0; j < W; ++j)
      if (inBlock[c + j]) acc.add(cols[c + j], wk * sum[j]);
  }
  return c;
}

// All columns: four at a time, then the rest one by one.
template <int P>
void contractAllColumns(const double* block, Eigen::Index rows, int m, int deg, const double* Nu, const double* Nv,
                        double wk, const int* cols, const char* inBlock, std::size_t nCols, WeightAccumulator& acc) {
  const std::size_t c = contractColumns<P, 4>(0, block, rows, m, deg, Nu, Nv, wk, cols, inBlock, nCols, acc);
  contractColumns<P, 1>(c, block, rows, m, deg, Nu, Nv, wk, cols, inBlock, nCols, acc);
}

}  // namespace

SparseWeights ManifoldSurface::manifoldVertexWeights(const SurfacePoint& p) const {
  // The control-point weights of each active chart (its blend share times the tensor-product basis
  // on a (degree + 1)^2 block of its grid) through that chart's patch operator F (grid^2 x its
  // columns, column-major): per column one dot product over the block (contractColumns), then one add
  // per column into the accumulator, instead of one per (control point, column). A column is listed
  // when F has a non-zero in the block (patchBlockColumn), as when the control-point weights were
  // scattered one by one.
  const ChartAtlas& atlas = topology_->atlas;
  const int m = topology_->options.grid, deg = topology_->options.degree;
  const BSplineBasis1D basis(deg, m);
  const ChartShares sh = chartShares(atlas, p);
  thread_local WeightAccumulator acc;
  acc.reset(static_cast<std::size_t>(topology_->manifold.nVertices()));
  double Nu[kMaxDegree + 1], Nv[kMaxDegree + 1];
  for (int k = 0; k < 4; ++k) {
    if (!(sh.b[k] > 0)) continue;
    const int chart = atlas.corner(p.quad, k).vertex;
    const double wk = sh.b[k] / sh.sum;
    const int iu = basis.evaluate(sh.w[k].real(), Nu);
    const int iv = basis.evaluate(sh.w[k].imag(), Nv);
    const Eigen::MatrixXd& F = topology_->patchOperator[chart];
    const auto& cols = topology_->patchColumns[chart];
    const std::size_t nCols = cols.size();
    const double* block = F.data() + static_cast<std::size_t>(iu * m + iv);
    const char* inBlock =
        topology_->patchBlockColumn[chart].data() + static_cast<std::size_t>(iu * (m - deg) + iv) * nCols;
    if (deg == 3)
      contractAllColumns<3>(block, F.rows(), m, deg, Nu, Nv, wk, cols.data(), inBlock, nCols, acc);
    else
      contractAllColumns<-1>(block, F.rows(), m, deg, Nu, Nv, wk, cols.data(), inBlock, nCols, acc);
  }
  return acc.take();
}

SparseWeights ManifoldSurface::generatorVertexWeights(const SurfacePoint& p) const {
  const SparseWeights mw = manifoldVertexWeights(p);
  const SparseMatrix& R = topology_->refinement;
  thread_local WeightAccumulator acc;
  acc.reset(static_cast<std::size_t>(topology_->generator.nVertices()));
  for (const auto& [index, weight] : mw)
    for (SparseMatrix::InnerIterator it(R, index); it; ++it) acc.add(static_cast<int>(it.col()), weight * it.value());
  return acc.take();
}

}  // namespace carpus
