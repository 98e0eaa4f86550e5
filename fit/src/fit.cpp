#include "carpus/fit/fit.h"

#include <Eigen/Dense>
#include <Eigen/SparseCholesky>
#ifdef CARPUS_HAVE_CHOLMOD
#include <Eigen/CholmodSupport>
// Present when the BLAS behind CHOLMOD is OpenBLAS (weak: null with any other BLAS).
extern "C" void openblas_set_num_threads(int) __attribute__((weak));
// Present when CHOLMOD was built with OpenMP (libgomp; weak: null without it).
extern "C" int omp_get_max_active_levels() __attribute__((weak));
extern "C" void omp_set_max_active_levels(int) __attribute__((weak));
#endif
#include <Eigen/SparseCore>
#include <algorithm>
#include <array>
#include <chrono>
#include <cstdint>
#include <limits>
#include <cmath>
#include <memory>
#include <numeric>
#include <sstream>
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include "carpus/surface/closest_point.h"
#include "carpus/surface/mesh_io.h"
#include "carpus/surface/point_tree.h"
#include "carpus/surface/tessellation.h"

namespace carpus::fit {
namespace {

using Clock = std::chrono::steady_clock;
using Sparse = Eigen::SparseMatrix<double>;
using Triplet = Eigen::Triplet<double>;

double secondsSince(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

struct Projection {
  std::vector<SurfacePoint> feet;
  Eigen::VectorXd distance, signedDistance;
  Eigen::MatrixX3d normals;
};

// Tessellation cells per quad side of the fit's query indexes. The indexes only seed and cull (the
// answers are refined on the smooth surface), so their cost decides: 2 x 2 cells (8 triangles a quad
// instead of 18) cost less to build and answer as fast on the fits' surfaces (a dense fit's 648 quads,
// a default fit's 162; docs/fit.md, twenty-third session).
constexpr int kFitIndexResolution = 2;

Projection projection(const std::vector<ClosestPoint>& cp) {
  Projection P;
  const Eigen::Index n = static_cast<Eigen::Index>(cp.size());
  P.feet.resize(n);
  P.distance.resize(n);
  P.signedDistance.resize(n);
  P.normals.resize(n, 3);
  for (Eigen::Index i = 0; i < n; ++i) {
    P.feet[i] = cp[i].foot;
    P.distance[i] = cp[i].distance;
    P.signedDistance[i] = cp[i].signedDistance;
    P.normals.row(i) = cp[i].normal.transpose();
  }
  return P;
}

// The data's closest points on S: global (cold) without seeds; with seeds either local refinements
// (no index) or, `certified`, global answers warm-started from them.
Projection project(const ManifoldSurface& S, const Eigen::MatrixX3d& D, const std::vector<SurfacePoint>* seeds,
                   int threads, bool certified = false) {
  SurfaceQueryOptions qo;
  qo.resolution = kFitIndexResolution;
  qo.buildIndex = seeds == nullptr || certified;
  qo.rayIndex = false;  // closest points only
  // A level's own projections (local refinements from the last feet) only set up its next system: they
  // stop after a Newton step of up to 1e-4 of the surface's size (0.0035 mm on a capitate) instead of
  // 1e-6, a step taken on the surface's quadratic model, which leaves the foot off by ~|S'''| |step|^3,
  // ~1e-9 mm; most then need one evaluation fewer. The reports' global projections keep the default.
  if (seeds && !certified) qo.tolerance = 1e-10;
  const SurfaceQuery Q(S, qo);
  return projection(!seeds      ? Q.closestPoints(D, threads)
                    : certified ? Q.closestPointsSeeded(D, *seeds, threads)
                                : Q.closestPointsFrom(D, *seeds, threads));
}

double rms(const Eigen::VectorXd& d) { return d.size() ? std::sqrt(d.squaredNorm() / static_cast<double>(d.size())) : 0.0; }

// The median of v (the upper one of an even count), reordering v.
double medianInPlace(std::vector<double>& v) {
  if (v.empty()) return 0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

double median(std::vector<double> v) { return medianInPlace(v); }

// Tukey biweights of signed residuals on a MAD scale.
Eigen::VectorXd tukeyWeights(const Eigen::VectorXd& r, double c, double minSigma) {
  std::vector<double> a(r.data(), r.data() + r.size());
  const double med = median(a);
  for (double& x : a) x = std::abs(x - med);
  const double sigma = std::max(1.4826 * median(a), minSigma);
  Eigen::VectorXd w(r.size());
  for (Eigen::Index i = 0; i < r.size(); ++i) {
    const double u = (r[i] - med) / (c * sigma);
    w[i] = std::abs(u) >= 1 ? 0.0 : (1 - u * u) * (1 - u * u);
  }
  return w;
}

// Data points binned in cubic cells of size h (21 bits per cell coordinate, counted from one cell below
// the data's minimum, so every neighbour of an occupied cell has non-negative coordinates): the points
// sorted by cell, one entry per occupied cell. Shared by the coherent residuals and the coverage check.
struct CellGrid {
  Eigen::RowVector3d lo;
  double h = 1;
  std::vector<std::pair<std::uint64_t, int>> byCell;  // (cell key, point), sorted
  std::vector<std::uint64_t> keys;                    // occupied cells, sorted
  std::vector<std::size_t> start;                     // keys.size() + 1 offsets into byCell

  CellGrid(const Eigen::MatrixX3d& D, double cell) : lo(D.colwise().minCoeff()) {
    const double ext = (D.colwise().maxCoeff() - lo).maxCoeff();
    h = std::max(cell, ext / double(1 << 20));
    byCell.resize(static_cast<std::size_t>(D.rows()));
    for (Eigen::Index i = 0; i < D.rows(); ++i) byCell[i] = {key(cellOf(D.row(i))), static_cast<int>(i)};
    std::sort(byCell.begin(), byCell.end());
    for (std::size_t a = 0; a < byCell.size(); ++a)
      if (a == 0 || byCell[a].first != byCell[a - 1].first) {
        keys.push_back(byCell[a].first);
        start.push_back(a);
      }
    start.push_back(byCell.size());
  }
  Eigen::Vector3i cellOf(const Eigen::RowVector3d& x) const {
    const Eigen::RowVector3d u = (x - lo) / h;
    return Eigen::Vector3i(static_cast<int>(std::floor(u[0])) + 1, static_cast<int>(std::floor(u[1])) + 1,
                           static_cast<int>(std::floor(u[2])) + 1);
  }
  static std::uint64_t key(const Eigen::Vector3i& c) {
    const std::uint64_t m = (std::uint64_t(1) << 21) - 1;
    return ((static_cast<std::uint64_t>(c[0]) & m) << 42) | ((static_cast<std::uint64_t>(c[1]) & m) << 21) |
           (static_cast<std::uint64_t>(c[2]) & m);
  }
  /// Calls f(point) for the points of the 3x3x3 block around cell c until f returns true; returns
  /// whether it did. The cells in (dx, dy, dz) order, dz fastest; cells outside the grid's range hold
  /// nothing. The cells of one (dx, dy) have consecutive keys (z is the key's low bits), so one search
  /// finds the first occupied one and the others follow it in `keys`: 9 binary searches per block
  /// instead of 27.
  template <class F>
  bool anyInBlock(const Eigen::Vector3i& c, F&& f) const {
    constexpr int kRange = 1 << 21;
    const int zLo = std::max(c[2] - 1, 0), zHi = std::min(c[2] + 1, kRange - 1);
    if (zLo > zHi) return false;
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy) {
        const int x = c[0] + dx, y = c[1] + dy;
        if (x < 0 || x >= kRange || y < 0 || y >= kRange) continue;
        const std::uint64_t first = key(Eigen::Vector3i(x, y, zLo)), last = key(Eigen::Vector3i(x, y, zHi));
        for (auto it = std::lower_bound(keys.begin(), keys.end(), first); it != keys.end() && *it <= last; ++it) {
          const std::size_t k = static_cast<std::size_t>(it - keys.begin());
          for (std::size_t a = start[k]; a < start[k + 1]; ++a)
            if (f(byCell[a].second)) return true;
        }
      }
    return false;
  }
};

// The data points of each point's neighbourhood: the 3x3x3 block of grid cells of size h around its
// cell (one list per occupied cell, shared by the points in it).
struct CellNeighbourhoods {
  std::vector<int> cellOf;                // per point
  std::vector<std::vector<int>> members;  // per occupied cell: the points of its block
};

CellNeighbourhoods cellNeighbourhoods(const Eigen::MatrixX3d& D, double h) {
  CellNeighbourhoods N;
  if (D.rows() == 0) return N;
  const CellGrid grid(D, h);
  N.cellOf.resize(static_cast<std::size_t>(D.rows()));
  for (std::size_t k = 0; k < grid.keys.size(); ++k)
    for (std::size_t a = grid.start[k]; a < grid.start[k + 1]; ++a) N.cellOf[grid.byCell[a].second] = static_cast<int>(k);
  N.members.resize(grid.keys.size());
  tbb::parallel_for(std::size_t(0), grid.keys.size(), [&](std::size_t c) {
    grid.anyInBlock(grid.cellOf(D.row(grid.byCell[grid.start[c]].second)), [&](int i) {
      N.members[c].push_back(i);
      return false;
    });
  });
  return N;
}

// Residuals relative to the median of their neighbourhood. Where the surface does not yet reach a real
// feature (a styloid tip, a groove), a whole neighbourhood of data points is off by the same amount and
// keeps its weight; a spurious point departs from its neighbours and is still rejected. A neighbourhood
// with fewer than minCount points (an isolated point) keeps the plain residual.
Eigen::VectorXd coherentResiduals(const CellNeighbourhoods& N, const Eigen::VectorXd& r, int minCount) {
  std::vector<double> trend(N.members.size(), 0.0);
  tbb::parallel_for(std::size_t(0), N.members.size(), [&](std::size_t c) {
    const std::vector<int>& m = N.members[c];
    if (static_cast<int>(m.size()) < minCount) return;
    thread_local std::vector<double> v;
    v.resize(m.size());
    for (std::size_t k = 0; k < m.size(); ++k) v[k] = r[m[k]];
    trend[c] = medianInPlace(v);
  });
  Eigen::VectorXd out(r.size());
  for (Eigen::Index i = 0; i < r.size(); ++i) out[i] = r[i] - trend[N.cellOf[i]];
  return out;
}

// Umbrella operator of a polyhedron: (L x)_v = x_v - mean of its edge neighbours.
Sparse umbrella(const PolyhedronTopology& T) {
  std::vector<Triplet> t;
  for (int v = 0; v < T.nVertices(); ++v) {
    std::vector<int> nb;
    for (int h : T.outgoingHalfedges(v)) nb.push_back(T.target(h));
    if (T.isBoundaryVertex(v)) nb.push_back(T.origin(T.prev(T.outgoingHalfedges(v).back())));
    t.emplace_back(v, v, 1.0);
    for (int u : nb) t.emplace_back(v, u, -1.0 / static_cast<double>(nb.size()));
  }
  Sparse L(T.nVertices(), T.nVertices());
  L.setFromTriplets(t.begin(), t.end());
  return L;
}

#ifdef CARPUS_HAVE_CHOLMOD
using LevelSolver = Eigen::CholmodSupernodalLLT<Sparse>;

// CHOLMOD's supernodal factorisation runs its assembly loops in OpenMP regions of a compiled-in 4
// threads (CHOLMOD_OMP_NUM_THREADS, which OMP_NUM_THREADS does not override). carpus parallelises
// above the solver, so those threads only contend with its own: on one core every region is a pair of
// context switches (a dense fit: ~20k, its wall time ~8% above its CPU time), and on two cores the
// factorisation is no faster with them. While it lives, this guard makes the calling thread's parallel
// regions inactive (max-active-levels 0; OpenMP 5.1 keeps that ICV per thread, as GCC's libgomp does).
// The factor is the same either way: the regions split independent columns.
class SerialOpenMP {
 public:
  SerialOpenMP() {
    if (omp_get_max_active_levels && omp_set_max_active_levels) {
      saved_ = omp_get_max_active_levels();
      omp_set_max_active_levels(0);
    }
  }
  ~SerialOpenMP() {
    if (saved_ >= 0) omp_set_max_active_levels(saved_);
  }
  SerialOpenMP(const SerialOpenMP&) = delete;
  SerialOpenMP& operator=(const SerialOpenMP&) = delete;

 private:
  int saved_ = -1;
};
#else
struct SerialOpenMP {};
using LevelSolver = Eigen::SimplicialLDLT<Sparse>;
#endif

// What one level's iterations share: the normal matrix's pattern and the solver's symbolic
// factorisation (ordering, supernodes). Both depend only on the free DOFs, the columns of each quad's
// rows and the regulariser's pattern, which stay the same from one iteration to the next unless data
// move into a quad that had none or a patch gains or loses enough data; solveLevel compares them and
// builds both again when any differs. Reused, they give the same matrix and the same factor.
struct SolveCache {
  int b = 0;
  std::vector<int> freeIndex;
  std::vector<std::vector<int>> quadCols;
  std::vector<int> regOuter, regInner;
  std::vector<std::int64_t> blockStart;  // the pattern, as in solveLevel
  std::vector<int> blockRow;
  std::unique_ptr<LevelSolver> solver;
  bool analysed = false;
  bool factored = false;  // the solver holds the factor of the last full solve (free DOFs as freeIndex, b)
};

// The scalar slot of free DOF f's coordinate c in a level's vectors: x, y and z of a DOF are three
// consecutive rows of one column when they couple (point-to-plane), one row of three columns otherwise.
inline double& dofSlot(Eigen::MatrixXd& M, bool coupled, int f, int c) { return coupled ? M(3 * f + c, 0) : M(f, c); }
inline double dofSlot(const Eigen::MatrixXd& M, bool coupled, int f, int c) {
  return coupled ? M(3 * f + c, 0) : M(f, c);
}

// Weighted, regularised, damped least squares of one level, assembled quad by quad.
//
// Each data point r gives the linear map S(p_r) = sum_i a_ri x_i over the free DOFs x_i (points in
// R^3). The residual is weighted by the 3x3 metric M_r = tau I + (1 - tau) n_r n_r^T: tau = 1 is
// the seed's point-to-point distance (x, y, z decouple: one factorisation, three right-hand sides);
// tau < 1 adds the point-to-plane (tangent-distance) term that makes the iteration converge like
// Gauss-Newton on the true squared distance, with the small tangential part keeping the system
// definite (the squared-distance minimisation of Pottmann et al. with a constant tangential weight).
// Data points whose feet share a quad share their columns, so a quad's contribution is one small
// dense product scattered once into the sparse normal matrix.
bool solveLevel(const std::vector<SparseWeights>& rows, const std::vector<SurfacePoint>& feet,
                const Eigen::MatrixX3d& normals, double tau, const Eigen::VectorXd& w, const Eigen::MatrixX3d& D,
                const Sparse& reg, double mu, const std::vector<int>& freeIndex, int nFree,
                Eigen::MatrixX3d& X, SolveCache& cache, const Eigen::MatrixX3d* regRhs = nullptr) {
  const bool coupled = tau < 1.0;
  const int b = coupled ? 3 : 1;  // scalar unknowns per free DOF
  const Eigen::Index dim = static_cast<Eigen::Index>(b) * nFree;
  const Eigen::Index n = static_cast<Eigen::Index>(rows.size());
  // Rows grouped by the quad of their foot point ("quad" below: a group). With few free DOFs (a
  // generator's vertices) and a few rows per quad (level 1 on a subsample: ~3), every row shares most of
  // its columns with every other: one group, one product over all rows instead of hundreds of products
  // over a few rows each (level 1 of a dense fit 10-15% faster). With many rows per quad the quads' own
  // products are cheaper than the dense one.
  int nQuads = 0;
  for (const auto& f : feet) nQuads = std::max(nQuads, f.quad + 1);
  const bool oneGroup = nFree <= 64 && n < 8 * static_cast<Eigen::Index>(nQuads);
  auto groupOf = [&](Eigen::Index r) { return oneGroup ? 0 : feet[static_cast<std::size_t>(r)].quad; };
  if (oneGroup) nQuads = 1;
  std::vector<int> start(static_cast<std::size_t>(nQuads) + 1, 0), order(static_cast<std::size_t>(n));
  for (Eigen::Index r = 0; r < n; ++r)
    if (w[r] > 0) ++start[groupOf(r) + 1];
  for (int q = 0; q < nQuads; ++q) start[q + 1] += start[q];
  {
    std::vector<int> fill(start.begin(), start.end() - 1);
    for (Eigen::Index r = 0; r < n; ++r)
      if (w[r] > 0) order[fill[groupOf(r)]++] = static_cast<int>(r);
  }
  // A quad's contribution, K = quadCols[q].size() (empty for a quad without rows): the lower triangles
  // of the K x K matrices C[p] = sum_r a_r a_r^T M_r(c, c') for the metric entries p = (c, c'), c <= c'
  // (one, the Gram matrix, when x, y and z decouple), and the right-hand side sum_r a_r (M_r t_r)^T (K x 3).
  struct Block {
    std::array<Eigen::MatrixXd, 6> C;
    Eigen::MatrixXd rhs;
  };
  // The metric entry (c, c') of M_r = tau I + (1 - tau) n_r n_r^T, in the order of Block::C.
  static constexpr int kPairRow[6] = {0, 1, 2, 1, 2, 2}, kPairCol[6] = {0, 1, 2, 0, 0, 1};
  static constexpr int kPairOf[3][3] = {{0, 3, 4}, {3, 1, 5}, {4, 5, 2}};
  std::vector<Block> blocks(static_cast<std::size_t>(nQuads));
  // The free columns of each quad's rows (sorted), then the pattern of the normal matrix in blocks
  // of b x b: block column j holds the block rows sharing a quad or a regulariser entry with j.
  std::vector<std::vector<int>> quadCols(static_cast<std::size_t>(nQuads));
  // A stamp per column keeps each once, so only the distinct columns are sorted (the rows of a quad
  // share most of theirs). One stamp array per thread: a quad's number marks its own columns.
  tbb::enumerable_thread_specific<std::vector<int>> stamps([&] { return std::vector<int>(static_cast<std::size_t>(nFree), -1); });
  tbb::parallel_for(tbb::blocked_range<int>(0, nQuads, 16), [&](const tbb::blocked_range<int>& range) {
    std::vector<int>& stamp = stamps.local();
    for (int q = range.begin(); q < range.end(); ++q) {
      std::vector<int>& c = quadCols[q];
      for (int k = start[q]; k < start[q + 1]; ++k)
        for (const auto& [i, a] : rows[order[k]]) {
          const int f = freeIndex[i];
          if (f < 0 || stamp[f] == q) continue;
          stamp[f] = q;
          c.push_back(f);
        }
      std::sort(c.begin(), c.end());
    }
  });
  const bool regCompressed = reg.isCompressed();
  auto sameReg = [&] {
    return regCompressed && cache.regOuter.size() == static_cast<std::size_t>(reg.outerSize()) + 1 &&
           cache.regInner.size() == static_cast<std::size_t>(reg.nonZeros()) &&
           std::equal(cache.regOuter.begin(), cache.regOuter.end(), reg.outerIndexPtr()) &&
           std::equal(cache.regInner.begin(), cache.regInner.end(), reg.innerIndexPtr());
  };
  const bool reuse = cache.analysed && cache.b == b && cache.freeIndex == freeIndex && cache.quadCols == quadCols &&
                     sameReg();
  if (!reuse) {
    cache.analysed = false;
    cache.b = b;
    cache.freeIndex = freeIndex;
    cache.quadCols = quadCols;
    if (regCompressed) {
      cache.regOuter.assign(reg.outerIndexPtr(), reg.outerIndexPtr() + reg.outerSize() + 1);
      cache.regInner.assign(reg.innerIndexPtr(), reg.innerIndexPtr() + reg.nonZeros());
    } else {
      cache.regOuter.clear();
      cache.regInner.clear();
    }
    // Column j's block rows: the union of quadCols[q] over the quads q with j among their columns, the
    // regulariser's entries and the diagonal (always: damping), from j down: the matrix is symmetric
    // and the solvers read its lower triangle only, so only that is assembled. A stamp per row index
    // keeps each row once, so only the distinct rows are sorted (a concatenation holds each about as
    // often as the quads around it).
    std::vector<std::vector<int>> colQuads(static_cast<std::size_t>(nFree));
    for (int q = 0; q < nQuads; ++q)
      for (int j : quadCols[q]) colQuads[j].push_back(q);
    std::vector<std::vector<int>> colRows(static_cast<std::size_t>(nFree));
    for (int k = 0; k < reg.outerSize(); ++k)
      for (Sparse::InnerIterator it(reg, k); it; ++it)
        if (freeIndex[it.row()] >= 0 && freeIndex[it.col()] >= 0)
          colRows[freeIndex[it.col()]].push_back(freeIndex[it.row()]);
    // Stamps per thread again (not the quads' arrays: a quad's number there could equal a column's here).
    tbb::enumerable_thread_specific<std::vector<int>> rowStamps(
        [&] { return std::vector<int>(static_cast<std::size_t>(nFree), -1); });
    tbb::parallel_for(tbb::blocked_range<int>(0, nFree, 256), [&](const tbb::blocked_range<int>& range) {
      std::vector<int>& stamp = rowStamps.local();
      std::vector<int> u;
      for (int j = range.begin(); j < range.end(); ++j) {
        u.clear();
        auto add = [&](int i) {
          if (i < j || stamp[i] == j) return;
          stamp[i] = j;
          u.push_back(i);
        };
        add(j);
        for (int i : colRows[j]) add(i);
        for (int q : colQuads[j])
          for (int i : quadCols[q]) add(i);
        std::sort(u.begin(), u.end());
        colRows[j].assign(u.begin(), u.end());
      }
    });
    std::vector<std::vector<int>>().swap(colQuads);
    std::vector<std::int64_t>& blockStart = cache.blockStart;
    blockStart.assign(static_cast<std::size_t>(nFree) + 1, 0);
    for (int j = 0; j < nFree; ++j) blockStart[j + 1] = blockStart[j] + static_cast<std::int64_t>(colRows[j].size());
    std::vector<int>& blockRow = cache.blockRow;
    blockRow.resize(static_cast<std::size_t>(blockStart[nFree]));
    for (int j = 0; j < nFree; ++j) std::copy(colRows[j].begin(), colRows[j].end(), blockRow.begin() + blockStart[j]);
    std::vector<std::vector<int>>().swap(colRows);
  }
  const std::vector<std::int64_t>& blockStart = cache.blockStart;
  const std::vector<int>& blockRow = cache.blockRow;
  const int bb = b * b;
  std::vector<double> vals(static_cast<std::size_t>(blockStart[nFree]) * bb, 0.0);  // column-major b x b blocks
  auto blockPosition = [&](int i, int j) {
    const auto first = blockRow.begin() + blockStart[j], last = blockRow.begin() + blockStart[j + 1];
    return static_cast<std::int64_t>(std::lower_bound(first, last, i) - blockRow.begin());
  };
  // Per thread, a free DOF's position among the columns of the quad at hand (written for the quad's
  // columns before its rows are read; each row's free columns are among them).
  tbb::enumerable_thread_specific<std::vector<int>> colPositions(
      [&] { return std::vector<int>(static_cast<std::size_t>(nFree), -1); });
  auto buildBlock = [&](int q) {
    Block& B = blocks[q];
    const std::vector<int>& cols = quadCols[q];
    const int r0 = start[q], r1 = start[q + 1];
    const int K = static_cast<int>(cols.size());
    if (K == 0) return;
    std::vector<int>& colPos = colPositions.local();
    for (int j = 0; j < K; ++j) colPos[cols[j]] = j;
    const int m = r1 - r0;
    Eigen::MatrixXd A = Eigen::MatrixXd::Zero(m, K);   // sqrt(w) a_r
    Eigen::MatrixX3d T(m, 3);                          // sqrt(w) (d_r - fixed part)
    for (int k = 0; k < m; ++k) {
      const int r = order[r0 + k];
      const double sw = std::sqrt(w[r]);
      Eigen::RowVector3d target = D.row(r);
      for (const auto& [i, a] : rows[r]) {
        const int f = freeIndex[i];
        if (f < 0) {
          target -= a * X.row(i);
          continue;
        }
        A(k, colPos[f]) += sw * a;
      }
      T.row(k) = sw * target;
    }
    // Only the lower triangles are formed (the scatter reads blocks (i, j) with i >= j), with
    // symmetric rank updates where the weights are positive.
    if (!coupled) {
      B.C[0].setZero(K, K);
      B.C[0].selfadjointView<Eigen::Lower>().rankUpdate(A.transpose());
      B.rhs.noalias() = A.transpose() * T;
      return;
    }
    // Point-to-plane: M_r = tau I + (1 - tau) n_r n_r^T weights each residual.
    Eigen::MatrixX3d MT(m, 3);
    Eigen::MatrixXd scaled(m, K);
    for (int p = 0; p < 6; ++p) {
      const int c = kPairRow[p], cc = kPairCol[p];
      B.C[p].setZero(K, K);
      if (c == cc) {  // tau + (1 - tau) n_c^2 > 0: a rank update with sqrt-scaled rows
        for (int k = 0; k < m; ++k) {
          const double nc = normals(order[r0 + k], c);
          scaled.row(k) = std::sqrt(tau + (1 - tau) * nc * nc) * A.row(k);
        }
        B.C[p].selfadjointView<Eigen::Lower>().rankUpdate(scaled.transpose());
      } else {
        for (int k = 0; k < m; ++k) {
          const Eigen::Index r = order[r0 + k];
          scaled.row(k) = ((1 - tau) * normals(r, c) * normals(r, cc)) * A.row(k);
        }
        B.C[p].triangularView<Eigen::Lower>() = A.transpose() * scaled;
      }
    }
    for (int k = 0; k < m; ++k) {
      const Eigen::RowVector3d nr = normals.row(order[r0 + k]);
      MT.row(k) = tau * T.row(k) + ((1 - tau) * nr.dot(T.row(k))) * nr;
    }
    B.rhs.noalias() = A.transpose() * MT;
  };
  Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(dim, coupled ? 1 : 3);
  // Blocks are built in parallel and scattered in chunks, so memory stays bounded.
  const int chunk = 256;
  for (int q0 = 0; q0 < nQuads; q0 += chunk) {
    const int q1 = std::min(nQuads, q0 + chunk);
    tbb::parallel_for(q0, q1, [&](int q) { buildBlock(q); });
    for (int q = q0; q < q1; ++q) {
      Block& B = blocks[q];
      const std::vector<int>& cols = quadCols[q];
      const int K = static_cast<int>(cols.size());
      if (K == 0) continue;
      for (int il = 0; il < K; ++il) {
        for (int c = 0; c < 3; ++c) dofSlot(rhs, coupled, cols[il], c) += B.rhs(il, c);
      }
      for (int jl = 0; jl < K; ++jl) {
        const int j = cols[jl];
        std::int64_t p = blockStart[j];
        for (int il = jl; il < K; ++il) {  // cols is sorted: rows from j down
          while (blockRow[p] < cols[il]) ++p;  // both sorted: a merge walk
          double* v = &vals[static_cast<std::size_t>(p) * bb];
          if (!coupled) {
            v[0] += B.C[0](il, jl);
            continue;
          }
          // Block (i, j) of the scalar matrix: entry (r, c) is C[(r, c)](il, jl) (M is symmetric).
          for (int c = 0; c < 3; ++c)
            for (int r = 0; r < 3; ++r) v[c * 3 + r] += B.C[kPairOf[r][c]](il, jl);
        }
      }
      B = Block{};
    }
  }
  // Regulariser over all DOFs restricted to the free ones (the same for x, y and z): fixed DOFs
  // contribute -Reg_ff' x_fixed to the right-hand side.
  for (int k = 0; k < reg.outerSize(); ++k)
    for (Sparse::InnerIterator it(reg, k); it; ++it) {
      const int fi = freeIndex[it.row()], fj = freeIndex[it.col()];
      if (fi < 0) continue;
      if (fj >= 0) {
        if (fi < fj) continue;  // the upper triangle is not assembled
        double* v = &vals[static_cast<std::size_t>(blockPosition(fi, fj)) * bb];
        for (int c = 0; c < b; ++c) v[c * b + c] += it.value();
      } else {
        for (int c = 0; c < 3; ++c) dofSlot(rhs, coupled, fi, c) -= it.value() * X(it.col(), c);
      }
    }
  // The regulariser's own right-hand side (a target other than zero), per DOF.
  if (regRhs)
    for (std::size_t i = 0; i < freeIndex.size(); ++i) {
      const int f = freeIndex[i];
      if (f < 0) continue;
      for (int c = 0; c < 3; ++c) dofSlot(rhs, coupled, f, c) += (*regRhs)(static_cast<Eigen::Index>(i), c);
    }
  // The scalar matrix (lower triangle): column b j + c holds rows b i + r of every block (i, j), i >= j,
  // and of the diagonal block (every column has one) the rows r >= c.
  Sparse N(dim, dim);
  N.resizeNonZeros(static_cast<Eigen::Index>(vals.size()) - static_cast<Eigen::Index>(nFree) * (bb - b) / 2);
  {
    int* outer = N.outerIndexPtr();
    int* inner = N.innerIndexPtr();
    double* value = N.valuePtr();
    std::int64_t k = 0;
    outer[0] = 0;
    for (int j = 0; j < nFree; ++j)
      for (int c = 0; c < b; ++c) {
        for (std::int64_t p = blockStart[j]; p < blockStart[j + 1]; ++p)
          for (int r = blockRow[p] == j ? c : 0; r < b; ++r) {  // the diagonal block from its diagonal down
            inner[k] = b * blockRow[p] + r;
            value[k] = vals[static_cast<std::size_t>(p) * bb + c * b + r];
            ++k;
          }
        outer[b * j + c + 1] = static_cast<int>(k);
      }
    CARPUS_ASSERT(k == N.nonZeros(), "normal matrix: ", k, " entries written for ", N.nonZeros());
  }
  std::vector<double>().swap(vals);
  Eigen::MatrixXd x0(dim, coupled ? 1 : 3);
  for (std::size_t i = 0; i < freeIndex.size(); ++i) {
    const int f = freeIndex[i];
    if (f < 0) continue;
    for (int c = 0; c < 3; ++c) dofSlot(x0, coupled, f, c) = X(static_cast<Eigen::Index>(i), c);
  }
  const double meanDiag = dim ? N.diagonal().sum() / static_cast<double>(dim) : 1.0;
  const double damp = std::max(mu * meanDiag, 1e-12 * meanDiag + 1e-300);
  for (Eigen::Index i = 0; i < dim; ++i) N.coeffRef(i, i) += damp;
  rhs += damp * x0;
#ifdef CARPUS_HAVE_CHOLMOD
  // Supernodal Cholesky: the dense blocks of overlapping charts (25 control points each) go through
  // BLAS-3 instead of one column at a time. BLAS runs on one thread: carpus parallelises above the
  // solver (points, bones, subjects), and OpenBLAS's own threads only oversubscribed the cores (the
  // demo's parallel fits took 1.5x as long; one fit alone is as fast on one BLAS thread as on two).
  static const bool blasSingleThreaded = [] {
    if (openblas_set_num_threads) openblas_set_num_threads(1);
    return true;
  }();
  (void)blasSingleThreaded;
#endif
  if (!cache.solver) cache.solver = std::make_unique<LevelSolver>();
  LevelSolver& solver = *cache.solver;
  [[maybe_unused]] const SerialOpenMP serial;
  if (!cache.analysed) {
    solver.analyzePattern(N);
    cache.analysed = solver.info() == Eigen::Success;
  }
  cache.factored = false;
  if (cache.analysed) solver.factorize(N);
  if (solver.info() != Eigen::Success) return false;
  cache.factored = true;
  const Eigen::MatrixXd x = solver.solve(rhs);
  if (solver.info() != Eigen::Success || !x.allFinite()) return false;
  for (std::size_t i = 0; i < freeIndex.size(); ++i) {
    const int f = freeIndex[i];
    if (f < 0) continue;
    for (int c = 0; c < 3; ++c) X(static_cast<Eigen::Index>(i), c) = dofSlot(x, coupled, f, c);
  }
  return true;
}

// A chord step: the same least squares as solveLevel with this iteration's rows, weights and targets,
// but solved with the factor that the cache holds from an earlier iteration of the level (its matrix
// stands in for this iteration's). x <- x - N_old^-1 g, with g the gradient of this iteration's
// objective at x (g = N x - rhs of the undamped system); its fixed point is the same as that of the
// full iteration, and it costs one pass over the rows and one solve instead of an assembly and a
// factorisation. Returns false (X untouched) when the cache holds no factor for the same free DOFs.
//
// `lift`, for level 2: the rows are `lift`'s control-point rows (controlPointWeights, a quarter of the
// cost of manifoldVertexWeights), the residuals are taken on its control points, and the gradient is
// carried to the manifold vertices through each chart's patch operator F_v (control points of v =
// F_v times its columns' vertices): g = sum_v F_v^T g_v, the same gradient as from the vertex rows.
bool chordStep(const std::vector<SparseWeights>& rows, const Eigen::MatrixX3d& normals, double tau,
               const Eigen::VectorXd& w, const Eigen::MatrixX3d& D, const Sparse& reg,
               const std::vector<int>& freeIndex, int nFree, Eigen::MatrixX3d& X, SolveCache& cache,
               const Eigen::MatrixX3d* regRhs = nullptr, const ManifoldSurface* lift = nullptr) {
  const bool coupled = tau < 1.0;
  const int b = coupled ? 3 : 1;
  if (!cache.factored || !cache.solver || cache.b != b || cache.freeIndex != freeIndex) return false;
  const Eigen::Index dim = static_cast<Eigen::Index>(b) * nFree;
  Eigen::MatrixXd g = Eigen::MatrixXd::Zero(dim, coupled ? 1 : 3);
  auto add = [&](int f, const Eigen::RowVector3d& v) {
    for (int c = 0; c < 3; ++c) dofSlot(g, coupled, f, c) += v[c];
  };
  const Eigen::Index n = static_cast<Eigen::Index>(rows.size());
  Eigen::MatrixX3d liftedCP;  // with `lift`: its control points (row-major there), the rows' unknowns
  if (lift) liftedCP = lift->controlPoints();
  const Eigen::MatrixX3d& Y = lift ? liftedCP : X;
  Eigen::MatrixX3d gLift;  // with `lift`: the gradient over the control points
  if (lift) gLift.setZero(Y.rows(), 3);
  for (Eigen::Index r = 0; r < n; ++r) {
    if (!(w[r] > 0)) continue;
    Eigen::RowVector3d res = -D.row(r);
    for (const auto& [i, a] : rows[r]) res += a * Y.row(i);
    if (coupled) {
      const Eigen::RowVector3d nr = normals.row(r);
      res = tau * res + ((1 - tau) * nr.dot(res)) * nr;
    }
    res *= w[r];
    if (lift) {
      for (const auto& [i, a] : rows[r]) gLift.row(i) += a * res;
    } else {
      for (const auto& [i, a] : rows[r])
        if (freeIndex[i] >= 0) add(freeIndex[i], a * res);
    }
  }
  if (lift) {
    const SurfaceTopology& T = lift->topology();
    const Eigen::Index nc = T.nControlPerPatch();
    for (int v = 0; v < lift->nCharts(); ++v) {
      const std::vector<int>& cols = T.patchColumns[static_cast<std::size_t>(v)];
      const Eigen::MatrixX3d up = T.patchOperator[static_cast<std::size_t>(v)].transpose() * gLift.middleRows(v * nc, nc);
      for (std::size_t c = 0; c < cols.size(); ++c)
        if (freeIndex[cols[c]] >= 0) add(freeIndex[cols[c]], up.row(static_cast<Eigen::Index>(c)));
    }
  }
  for (int k = 0; k < reg.outerSize(); ++k)
    for (Sparse::InnerIterator it(reg, k); it; ++it)
      if (freeIndex[it.row()] >= 0) add(freeIndex[it.row()], it.value() * X.row(it.col()));
  if (regRhs)
    for (std::size_t i = 0; i < freeIndex.size(); ++i)
      if (freeIndex[i] >= 0) add(freeIndex[i], -regRhs->row(static_cast<Eigen::Index>(i)));
  const Eigen::MatrixXd step = cache.solver->solve(g);
  if (cache.solver->info() != Eigen::Success || !step.allFinite()) return false;
  for (std::size_t i = 0; i < freeIndex.size(); ++i) {
    const int f = freeIndex[i];
    if (f < 0) continue;
    for (int c = 0; c < 3; ++c) X(static_cast<Eigen::Index>(i), c) -= dofSlot(step, coupled, f, c);
  }
  return true;
}

// A spatially even subsample of about `target` points (all of them when there are fewer): one point
// per cell of a cubic grid, the one nearest the cell centre, with the cell size adjusted to the count.
// CT contours are dense along the slices and sparse across them; the subsample evens that out.
// Returns the picked rows of D, ascending (all rows when there are no more than `target`).
std::vector<int> evenSubsampleRows(const Eigen::MatrixX3d& D, Eigen::Index target) {
  const Eigen::Index n = D.rows();
  if (target <= 0 || n <= target) {
    std::vector<int> all(static_cast<std::size_t>(n));
    for (Eigen::Index i = 0; i < n; ++i) all[static_cast<std::size_t>(i)] = static_cast<int>(i);
    return all;
  }
  const Eigen::RowVector3d lo = D.colwise().minCoeff();
  const Eigen::RowVector3d ext = D.colwise().maxCoeff() - lo;
  // Points on a surface: occupied cells ~ area / h^2; start from the bounding-box faces' area.
  const double area = 2 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2]);
  double h = std::sqrt(std::max(area, 1e-12) / static_cast<double>(target));
  std::vector<int> picked;
  for (int pass = 0; pass < 4; ++pass) {
    std::vector<std::pair<std::uint64_t, int>> cell(static_cast<std::size_t>(n));
    std::vector<double> off(static_cast<std::size_t>(n));
    for (Eigen::Index i = 0; i < n; ++i) {
      const Eigen::RowVector3d u = (D.row(i) - lo) / h;
      const std::uint64_t cx = static_cast<std::uint64_t>(u[0]), cy = static_cast<std::uint64_t>(u[1]),
                          cz = static_cast<std::uint64_t>(u[2]);
      cell[i] = {(cx << 42) | (cy << 21) | cz, static_cast<int>(i)};
      const Eigen::RowVector3d c(std::floor(u[0]) + 0.5, std::floor(u[1]) + 0.5, std::floor(u[2]) + 0.5);
      off[i] = (u - c).squaredNorm();
    }
    std::sort(cell.begin(), cell.end());
    picked.clear();
    for (std::size_t a = 0; a < cell.size();) {
      std::size_t b = a, best = a;
      while (b < cell.size() && cell[b].first == cell[a].first) {
        if (off[cell[b].second] < off[cell[best].second]) best = b;
        ++b;
      }
      picked.push_back(cell[best].second);
      a = b;
    }
    const double ratio = static_cast<double>(picked.size()) / static_cast<double>(target);
    if (ratio > 0.8 && ratio < 1.25) break;
    h *= std::sqrt(ratio);
  }
  std::sort(picked.begin(), picked.end());
  return picked;
}

// The rows `rows` of D, in that order.
Eigen::MatrixX3d rowsOf(const Eigen::MatrixX3d& D, const std::vector<int>& rows) {
  Eigen::MatrixX3d out(static_cast<Eigen::Index>(rows.size()), 3);
  for (std::size_t k = 0; k < rows.size(); ++k) out.row(static_cast<Eigen::Index>(k)) = D.row(rows[k]);
  return out;
}

// The rows of D that evenSubsampleRows picks.
Eigen::MatrixX3d evenSubsample(const Eigen::MatrixX3d& D, Eigen::Index target) {
  return rowsOf(D, evenSubsampleRows(D, target));
}

// The rows `rows` of a projection (of D onto S): the projection of those points of D onto S.
Projection restrictRows(const Projection& P, const std::vector<int>& rows) {
  Projection R;
  const Eigen::Index m = static_cast<Eigen::Index>(rows.size());
  R.feet.resize(rows.size());
  R.distance.resize(m);
  R.signedDistance.resize(m);
  R.normals.resize(m, 3);
  for (Eigen::Index k = 0; k < m; ++k) {
    const int r = rows[static_cast<std::size_t>(k)];
    R.feet[static_cast<std::size_t>(k)] = P.feet[static_cast<std::size_t>(r)];
    R.distance[k] = P.distance[r];
    R.signedDistance[k] = P.signedDistance[r];
    R.normals.row(k) = P.normals.row(r);
  }
  return R;
}

// Similarity (scale s, rotation R, translation t) minimising sum |s R q + t - d|^2 (Umeyama).
void umeyama(const Eigen::MatrixX3d& Q, const Eigen::MatrixX3d& D, double& s, Eigen::Matrix3d& R, Eigen::Vector3d& t) {
  const Eigen::RowVector3d mq = Q.colwise().mean(), md = D.colwise().mean();
  const Eigen::MatrixX3d q = Q.rowwise() - mq, d = D.rowwise() - md;
  const Eigen::Matrix3d C = d.transpose() * q / static_cast<double>(Q.rows());
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(C, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d S = Eigen::Matrix3d::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0) S(2, 2) = -1;
  R = svd.matrixU() * S * svd.matrixV().transpose();
  const double varq = q.squaredNorm() / static_cast<double>(Q.rows());
  s = (svd.singularValues().asDiagonal() * S).trace() / varq;
  t = md.transpose() - s * R * mq.transpose();
}

// Sites on the open boundary of S: `perEdge` points on every boundary edge of the manifold
// polyhedron (corner k -> k + 1 of quad q; corners at (0, 0), (1, 0), (1, 1), (0, 1)), the edge's
// ends excluded. Empty for a closed surface.
std::vector<SurfacePoint> boundarySites(const ManifoldSurface& S, int perEdge) {
  std::vector<SurfacePoint> out;
  const PolyhedronTopology& M = S.topology().manifold;
  for (int q = 0; q < M.nFaces(); ++q)
    for (int k = 0; k < 4; ++k) {
      if (M.twin(M.faceHalfedge(q) + k) >= 0) continue;
      for (int i = 1; i <= perEdge; ++i) {
        const double u = static_cast<double>(i) / (perEdge + 1);
        const double s = k == 0 ? u : k == 1 ? 1.0 : k == 2 ? 1.0 - u : 0.0;
        const double t = k == 0 ? 0.0 : k == 1 ? u : k == 2 ? 1.0 : 1.0 - u;
        out.push_back({q, s, t});
      }
    }
  return out;
}

// Boundary rows: each boundary site's current position and the point of D nearest to it (its
// target; D is the data's open boundary when known, else all data). Brute force (a few hundred sites).
struct BoundaryRows {
  std::vector<SurfacePoint> sites;
  Eigen::MatrixX3d targets, directions;  // unit (target - position), or the surface normal when they coincide
};

BoundaryRows boundaryRows(const ManifoldSurface& S, const std::vector<SurfacePoint>& sites, const Eigen::MatrixX3d& D) {
  BoundaryRows b;
  b.sites = sites;
  const Eigen::Index m = static_cast<Eigen::Index>(sites.size());
  b.targets.resize(m, 3);
  b.directions.resize(m, 3);
  tbb::parallel_for(Eigen::Index(0), m, [&](Eigen::Index k) {
    const Eigen::Vector3d x = S.position(sites[static_cast<std::size_t>(k)]);
    Eigen::Index best = 0;
    (D.rowwise() - x.transpose()).rowwise().squaredNorm().minCoeff(&best);
    b.targets.row(k) = D.row(best);
    const Eigen::Vector3d e = D.row(best).transpose() - x;
    const double len = e.norm();
    b.directions.row(k) = (len > 1e-12 ? Eigen::Vector3d(e / len) : S.normal(sites[static_cast<std::size_t>(k)])).transpose();
  });
  return b;
}

struct Similarity {
  double s = 1;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  Eigen::MatrixX3d apply(const Eigen::MatrixX3d& X) const {
    return ((s * X * R.transpose()).rowwise() + t.transpose());
  }
};

// The cloud's core: its coordinate-wise median and the median distance of the points from it (robust
// against a minority of stray points, however far).
struct CloudCore {
  Eigen::Vector3d centre;
  double medianRadius = 0;
};

CloudCore cloudCore(const Eigen::MatrixX3d& D) {
  CloudCore c;
  for (int k = 0; k < 3; ++k) c.centre[k] = median(std::vector<double>(D.col(k).data(), D.col(k).data() + D.rows()));
  std::vector<double> r(static_cast<std::size_t>(D.rows()));
  for (Eigen::Index i = 0; i < D.rows(); ++i) r[static_cast<std::size_t>(i)] = (D.row(i).transpose() - c.centre).norm();
  c.medianRadius = medianInPlace(r);
  return c;
}

// Points farther than this many median radii from the cloud's median are no part of a bone's shape
// (a bone's farthest points lie within ~3 of them): the alignment's principal axes leave them out.
constexpr double kCoreRadii = 10;

// Data whose smallest principal spread (RMS along the axis) is below this fraction of the largest are
// called flat (measured: the nine real carpal bones 0.46-0.73 of it, the real distal radius 0.69, the
// phantom torus 0.19).
constexpr double kFlatSpread = 0.01;

// Weight 1 for the points of D within kCoreRadii median radii of its median (its core c), 0 beyond.
Eigen::VectorXd coreWeights(const Eigen::MatrixX3d& D, const CloudCore& c) {
  Eigen::VectorXd w(D.rows());
  for (Eigen::Index i = 0; i < D.rows(); ++i)
    w[i] = (D.row(i).transpose() - c.centre).norm() <= kCoreRadii * c.medianRadius ? 1.0 : 0.0;
  return w;
}

// Principal axes of a point set (columns sorted by decreasing variance), centroid, variance sum, and
// when asked the variance along each axis (the same order, clamped at 0).
void principalAxes(const Eigen::MatrixX3d& X, const Eigen::VectorXd& weights, Eigen::Vector3d& c, Eigen::Matrix3d& U,
                   double& var, Eigen::Vector3d* axisVariance = nullptr) {
  const double W = weights.sum();
  c = (X.transpose() * weights) / W;
  const Eigen::MatrixX3d Y = X.rowwise() - c.transpose();
  const Eigen::Matrix3d C = Y.transpose() * weights.asDiagonal() * Y / W;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(C);
  U.col(0) = es.eigenvectors().col(2);
  U.col(1) = es.eigenvectors().col(1);
  U.col(2) = U.col(0).cross(U.col(1));
  var = C.trace();
  if (axisVariance) *axisVariance = es.eigenvalues().reverse().cwiseMax(0.0);
}

// Initial alignment: principal axes + scale (24 right-handed axis assignments), then trimmed similarity ICP.
// `all`: the global projection of D onto sim(S), from the alignment's own index of S (a similarity
// keeps closest points: the feet of sim^-1(D) on S, distances times s, normals turned by R), so that
// the aligned surface needs no index of its own.
// `core`: the data's core (cloudCore), whose far points the principal axes leave out.
Similarity align(const ManifoldSurface& S, const Eigen::MatrixX3d& D, const CloudCore& core, const FitOptions& o,
                 Projection& all) {
  SurfaceQueryOptions qo;
  qo.resolution = kFitIndexResolution;
  qo.rayIndex = false;  // closest points only
  const SurfaceQuery Q(S, qo);
  const Tessellation& T = Q.tessellation();
  // Area-weighted vertices of the tessellation.
  Eigen::VectorXd area = Eigen::VectorXd::Zero(T.mesh.nVertices());
  for (const auto& f : T.mesh.faces) {
    const Eigen::Vector3d a = T.mesh.vertices.row(f[0]), b = T.mesh.vertices.row(f[1]), c = T.mesh.vertices.row(f[2]);
    const double A = 0.5 * (b - a).cross(c - a).norm() / 3.0;
    for (int v : f) area[v] += A;
  }
  Eigen::Vector3d cg, cd;
  Eigen::Matrix3d Ug, Ud;
  double vg, vd;
  principalAxes(T.mesh.vertices, area, cg, Ug, vg);
  // The data's axes and spread without the points beyond kCoreRadii median radii of the cloud's median
  // (a stray point a metre away would otherwise set both; all weights are 1 on a bone's own points).
  principalAxes(D, o.grossOutlierFactor > 0 ? coreWeights(D, core) : Eigen::VectorXd::Ones(D.rows()), cd, Ud, vd);
  const double s0 = std::sqrt(vd / vg);
  const int n = static_cast<int>(D.rows());
  // Subsample for the multi-start.
  const int stride = std::max(1, n / 3000);
  Eigen::MatrixX3d Dsub((n + stride - 1) / stride, 3);
  for (int i = 0, k = 0; i < n; i += stride) Dsub.row(k++) = D.row(i);

  // The data's open boundary (e.g. the cut at a scan's field of view), when known and the generator
  // is open too: the surface's boundary is matched to it. Each ICP step adds pairs (a boundary site,
  // its nearest data-boundary point), together a tenth of the data pairs, and the starts are ranked
  // by the RMS of both kinds; extra starts turn the generator's axis from its centroid to its
  // boundary onto the data's. Without it an open generator may lay its closed end over the cut,
  // where nothing tells a data-to-surface RMS that the surface runs on past the data.
  const Eigen::MatrixX3d& DB = o.dataBoundary;
  std::vector<SurfacePoint> gSites;
  Eigen::MatrixX3d gB;
  if (DB.rows() > 0) gSites = boundarySites(S, 4);
  const bool useBoundary = !gSites.empty();
  if (useBoundary) {
    gB.resize(static_cast<Eigen::Index>(gSites.size()), 3);
    for (std::size_t k = 0; k < gSites.size(); ++k) gB.row(static_cast<Eigen::Index>(k)) = S.position(gSites[k]).transpose();
  }
  // Pairs (generator boundary point, nearest data-boundary point) under sim, and their RMS (data frame).
  auto boundaryPairs = [&](const Similarity& sim, Eigen::MatrixX3d& Gp, Eigen::MatrixX3d& Dp) {
    const Eigen::Index m = gB.rows();
    Gp = gB;
    Dp.resize(m, 3);
    double sum = 0;
    for (Eigen::Index k = 0; k < m; ++k) {
      const Eigen::Vector3d x = sim.s * (sim.R * gB.row(k).transpose()) + sim.t;
      Eigen::Index j = 0;
      sum += (DB.rowwise() - x.transpose()).rowwise().squaredNorm().minCoeff(&j);
      Dp.row(k) = DB.row(j);
    }
    return std::sqrt(sum / static_cast<double>(std::max<Eigen::Index>(1, m)));
  };

  // The proxy of the multi-start: a tessellation of S with at least ~2,500 vertices (about 0.6 mm
  // apart on a carpal bone) in a kd-tree; a data point's foot is its projection onto the tangent plane of
  // the nearest vertex (the vertex itself on the surface's boundary, where the plane runs on past
  // the surface). It ranks the starts and brings them near their optimum at a fraction of the cost
  // of smooth closest points; the final ICP's last iterations use the smooth surface.
  const int proxyRes = std::max(1, static_cast<int>(std::ceil(std::sqrt(2500.0 / std::max(1, S.nQuads())))));
  const Tessellation proxyT = proxyRes == qo.resolution ? Tessellation{} : tessellate(S, proxyRes);
  const Tessellation& PT = proxyRes == qo.resolution ? T : proxyT;
  const PointTree proxyTree(PT.mesh.vertices);
  std::vector<char> proxyBoundary(static_cast<std::size_t>(PT.mesh.nVertices()), 0);  // 1: no tangent plane
  for (int v : boundaryVertexIndices(PT.mesh)) proxyBoundary[v] = 1;
  for (int v = 0; v < PT.mesh.nVertices(); ++v)  // no plane without a proper normal (a degenerate point)
    if (!(std::abs(PT.mesh.normals.row(v).norm() - 1.0) < 1e-6)) proxyBoundary[v] = 1;

  // The data's feet under sim (data into the generator frame: y = R^T (d - t) / s), the best 90% of
  // them by distance, and their RMS in the data frame. `state` carries, per data row, the previous
  // ICP step's smooth foot (smooth mode: local refinement from it instead of the global search; ICP
  // moves the data a little per step, so they are the global feet but where a step carries a point
  // across a thin part, which ICP tolerates: the trimming drops the worst 10%) or the previous
  // nearest proxy vertex (the kd-tree's starting bound).
  struct Trimmed {
    Eigen::MatrixX3d feet;                       // generator frame
    std::vector<std::pair<double, int>> byDist;  // (distance, data index), the `keep` nearest first
    std::size_t keep = 0;
    double rms = 0;
  };
  struct IcpState {
    // The smooth steps' feet with the surface's model there (FootModel): the surface stays while the
    // data move, so the next step's warm queries need no evaluation at their seeds.
    std::vector<FootModel> feet;
    std::vector<int> vertex;
  };
  auto trimmed = [&](const Similarity& sim, const Eigen::MatrixX3d& data, bool proxy, IcpState& state) {
    Trimmed t;
    const Eigen::MatrixX3d Y = ((data.rowwise() - sim.t.transpose()) * sim.R) / sim.s;
    const Eigen::Index rows = Y.rows();
    t.feet.resize(rows, 3);
    t.byDist.resize(static_cast<std::size_t>(rows));
    if (proxy) {
      state.vertex.resize(static_cast<std::size_t>(rows), -1);
      for (Eigen::Index i = 0; i < rows; ++i) {
        const Eigen::Vector3d y = Y.row(i).transpose();
        const int k = proxyTree.nearest(y, state.vertex[i]);
        state.vertex[i] = k;
        const Eigen::Vector3d p = PT.mesh.vertices.row(k).transpose();
        Eigen::Vector3d f = p;
        if (!proxyBoundary[k]) {
          const Eigen::Vector3d nk = PT.mesh.normals.row(k).transpose();
          f = y - nk.dot(y - p) * nk;
        }
        t.feet.row(i) = f.transpose();
        t.byDist[i] = {(y - f).norm(), static_cast<int>(i)};
      }
    } else {
      // The first smooth step after proxy steps starts each row from the proxy's nearest vertex (a point
      // of S, its site), as the later ones start from the previous step's foot.
      if (state.feet.empty() && state.vertex.size() == static_cast<std::size_t>(rows)) {
        state.feet.resize(static_cast<std::size_t>(rows));
        for (Eigen::Index i = 0; i < rows; ++i) state.feet[i].foot = PT.sites[state.vertex[i]];
      }
      const std::vector<ClosestPoint> cp = state.feet.empty()
                                               ? Q.closestPoints(Y, o.threads, &state.feet)
                                               : Q.closestPointsFrom(Y, state.feet, o.threads, &state.feet);
      for (std::size_t i = 0; i < cp.size(); ++i) {
        t.feet.row(static_cast<Eigen::Index>(i)) = cp[i].position.transpose();
        t.byDist[i] = {cp[i].distance, static_cast<int>(i)};
      }
    }
    // The `keep` nearest first (among themselves in no particular, but a deterministic, order).
    t.keep = std::min(t.byDist.size(), std::max<std::size_t>(6, t.byDist.size() * 9 / 10));
    std::nth_element(t.byDist.begin(), t.byDist.begin() + static_cast<std::ptrdiff_t>(t.keep), t.byDist.end());
    double sum = 0;
    for (std::size_t k = 0; k < t.keep; ++k) sum += t.byDist[k].first * t.byDist[k].first;
    t.rms = std::sqrt(sum / static_cast<double>(t.keep)) * sim.s;
    return t;
  };

  // The last `exactLast` iterations project onto the smooth surface, the others onto the proxy.
  auto icp = [&](Similarity sim, const Eigen::MatrixX3d& data, int iterations, int exactLast, double* outRms) {
    double err = 0;
    IcpState state;
    for (int it = 0; it < iterations; ++it) {
      const Trimmed t = trimmed(sim, data, it < iterations - exactLast, state);
      const std::size_t keep = t.keep;
      Eigen::MatrixX3d Qp(keep, 3), Dp(keep, 3);
      for (std::size_t k = 0; k < keep; ++k) {
        Qp.row(k) = t.feet.row(t.byDist[k].second);
        Dp.row(k) = data.row(t.byDist[k].second);
      }
      err = t.rms;
      if (useBoundary) {
        Eigen::MatrixX3d Gb, Db;
        const double be = boundaryPairs(sim, Gb, Db);
        err = std::sqrt(err * err + be * be);
        const Eigen::Index reps = std::max<Eigen::Index>(1, static_cast<Eigen::Index>(keep) / (10 * Gb.rows()));
        const Eigen::Index k0 = Qp.rows();
        Qp.conservativeResize(k0 + reps * Gb.rows(), 3);
        Dp.conservativeResize(k0 + reps * Gb.rows(), 3);
        for (Eigen::Index r = 0; r < reps; ++r) {
          Qp.middleRows(k0 + r * Gb.rows(), Gb.rows()) = Gb;
          Dp.middleRows(k0 + r * Gb.rows(), Gb.rows()) = Db;
        }
      }
      umeyama(Qp, Dp, sim.s, sim.R, sim.t);
    }
    if (outRms) {
      *outRms = err;
      if (useBoundary) {  // the score of the final similarity
        Eigen::MatrixX3d Gb, Db;
        IcpState fresh;
        const double de = trimmed(sim, data, exactLast == 0, fresh).rms;
        const double be = boundaryPairs(sim, Gb, Db);
        *outRms = std::sqrt(de * de + be * be);
      }
    }
    return sim;
  };

  // Every right-handed assignment of the generator's principal axes to the data's (6 orders x 4 sign
  // choices): instances of one bone type in other proportions can order their axes differently. Each
  // start gets 3 ICP iterations on a small subsample; the 8 best get 5 more on the larger one.
  const int stride1 = std::max(1, n / 1000);
  Eigen::MatrixX3d Dsmall((n + stride1 - 1) / stride1, 3);
  for (int i = 0, k = 0; i < n; i += stride1) Dsmall.row(k++) = D.row(i);
  const double signs[4][3] = {{1, 1, 1}, {1, -1, -1}, {-1, 1, -1}, {-1, -1, 1}};
  const int orders[6][3] = {{0, 1, 2}, {1, 0, 2}, {0, 2, 1}, {2, 1, 0}, {1, 2, 0}, {2, 0, 1}};
  std::vector<std::pair<double, Similarity>> starts;
  for (const auto& order : orders)
    for (const auto& sg : signs) {
      Eigen::Matrix3d P = Eigen::Matrix3d::Zero();  // generator axis order[k] -> data axis k
      for (int k = 0; k < 3; ++k) P(k, order[k]) = 1;
      Eigen::Vector3d sv(sg[0], sg[1], sg[2]);
      if (P.determinant() < 0) sv = -sv;
      Similarity sim;
      sim.s = s0;
      sim.R = Ud * sv.asDiagonal() * P * Ug.transpose();
      sim.t = cd - s0 * sim.R * cg;
      double err;
      sim = icp(sim, Dsmall, 3, 0, &err);
      starts.emplace_back(err, sim);
    }
  if (useBoundary) {
    // The generator's axis (area centroid -> boundary centroid) onto the data's, in 8 turns about it.
    const Eigen::Vector3d ag = gB.colwise().mean().transpose() - cg, ad = DB.colwise().mean().transpose() - cd;
    if (ag.norm() > 0 && ad.norm() > 0) {
      const Eigen::Matrix3d R0 = Eigen::Quaterniond::FromTwoVectors(ag, ad).toRotationMatrix();
      for (int k = 0; k < 8; ++k) {
        Similarity sim;
        sim.s = s0;
        sim.R = Eigen::AngleAxisd(k * 0.25 * 3.14159265358979323846, ad.normalized()).toRotationMatrix() * R0;
        sim.t = cd - s0 * sim.R * cg;
        double err;
        sim = icp(sim, Dsmall, 3, 0, &err);
        starts.emplace_back(err, sim);
      }
    }
  }
  std::stable_sort(starts.begin(), starts.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<std::pair<double, Similarity>> refined;
  for (std::size_t k = 0; k < std::min<std::size_t>(8, starts.size()); ++k) {
    double err;
    const Similarity sim = icp(starts[k].second, Dsub, 5, 0, &err);
    refined.emplace_back(err, sim);
  }
  // Nearly symmetric bones fit almost equally well turned by 180 degrees; among the starts within
  // `alignTies` of the best RMS the one that turns the generator least wins: scans of one bone type
  // usually share the scanner's anatomical frame, and the generator is drawn in it.
  double bestErr = std::numeric_limits<double>::infinity();
  for (const auto& r : refined) bestErr = std::min(bestErr, r.first);
  Similarity best;
  double bestAngle = std::numeric_limits<double>::infinity();
  for (const auto& [err, sim] : refined) {
    if (err > (1 + o.alignTies) * bestErr) continue;
    const double angle = Eigen::AngleAxisd(sim.R).angle();
    if (angle < bestAngle - 1e-9) {
      bestAngle = angle;
      best = sim;
    }
  }
  // The final refinement on all data, or on an even subsample when the levels subsample too.
  // All but its last 3 iterations run on the proxy (they only bring the similarity near the
  // optimum: on control 1's six dense fits the final distances then move by < 0.0005 mm).
  const Similarity sim = icp(best, o.samplesPerVertex > 0 ? evenSubsample(D, 5000) : D, std::max(1, o.alignIterations), 3, nullptr);
  if (sim.s > 0 && std::isfinite(sim.s) && sim.R.allFinite() && sim.t.allFinite()) {
    all = projection(Q.closestPoints(((D.rowwise() - sim.t.transpose()) * sim.R) / sim.s, o.threads));
    all.distance *= sim.s;
    all.signedDistance *= sim.s;
    all.normals = all.normals * sim.R.transpose();
  } else {  // a degenerate similarity (no scale): the aligned surface is projected onto directly
    ManifoldSurface aligned = S;
    aligned.setGeneratorPositions(sim.apply(S.generatorPositions()));
    all = project(aligned, D, nullptr, o.threads);
  }
  return sim;
}

// Seed scheme, level 3: each patch fitted alone to the data projecting into its support, with the
// 5x5 grid of tangent-plane constraints and the thin-plate term.
int fitPatchesSeed(ManifoldSurface& S, const Eigen::MatrixX3d& D, const Projection& P, const FitOptions& o, int minPts) {
  const ChartAtlas& atlas = S.atlas();
  const int m = S.options().grid, nc = m * m;
  const int nCharts = S.nCharts();
  std::vector<std::vector<std::pair<int, Complex>>> members(nCharts);  // data index, chart coordinate
  for (Eigen::Index r = 0; r < D.rows(); ++r) {
    const SurfacePoint& p = P.feet[r];
    for (int k = 0; k < 4; ++k) {
      const CornerMap& c = atlas.corner(p.quad, k);
      const Complex w = atlas.toChart(p, k);
      if (absFast(w) < atlas.blend().r1()) members[c.vertex].emplace_back(static_cast<int>(r), w);
    }
  }
  const Eigen::MatrixXd TP = controlGridThinPlate(m);
  ControlPoints G = S.controlPoints();
  const ManifoldSurface current = S;
  std::vector<char> fitted(nCharts, 0);
  tbb::parallel_for(0, nCharts, [&](int v) {
    const auto& mem = members[v];
    if (static_cast<int>(mem.size()) < minPts) return;
    Eigen::MatrixXd N = Eigen::MatrixXd::Zero(nc, nc);
    Eigen::MatrixX3d rhs = Eigen::MatrixX3d::Zero(nc, 3);
    auto addRow = [&](Complex w, const Eigen::Vector3d& target, double weight) {
      const Eigen::VectorXd row = current.patchBasis(w);
      N.noalias() += weight * row * row.transpose();
      rhs.noalias() += weight * row * target.transpose();
    };
    for (const auto& [r, w] : mem) addRow(w, D.row(r).transpose(), 1.0);
    // 5x5 grid constraints: target = inverse-distance average of the four nearest data points that
    // surround the grid point in its tangent plane (one per quadrant).
    const bool boundary = atlas.chart(v).boundary;
    for (int gi = 0; gi < 5; ++gi)
      for (int gj = 0; gj < 5; ++gj) {
        const Complex w(-0.6 + 0.3 * gi, boundary ? 0.15 * gj : -0.6 + 0.3 * gj);
        const SurfacePoint sp = atlas.fromChart(v, w);
        const SurfaceGeometry g = current.geometry(sp);
        const Eigen::Vector3d t1 = g.d1, t2 = g.normal.cross(g.d1);
        double bestD[4] = {1e300, 1e300, 1e300, 1e300};
        int bestR[4] = {-1, -1, -1, -1};
        for (const auto& [r, wr] : mem) {
          const Eigen::Vector3d e = D.row(r).transpose() - g.position;
          const double a = e.dot(t1), b = e.dot(t2);
          const double d2 = a * a + b * b;
          const int quadrant = (a >= 0 ? 0 : 1) + (b >= 0 ? 0 : 2);
          if (d2 < bestD[quadrant]) {
            bestD[quadrant] = d2;
            bestR[quadrant] = r;
          }
        }
        if (bestR[0] < 0 || bestR[1] < 0 || bestR[2] < 0 || bestR[3] < 0) continue;
        Eigen::Vector3d target = Eigen::Vector3d::Zero();
        double wsum = 0;
        for (int q = 0; q < 4; ++q) {
          const double wq = 1.0 / (std::sqrt(bestD[q]) + 1e-9);
          target += wq * D.row(bestR[q]).transpose();
          wsum += wq;
        }
        addRow(w, target / wsum, o.alphaC);
      }
    const double lambda = o.smoothness * static_cast<double>(std::max<std::size_t>(1, mem.size())) / nc;
    N += lambda * TP;
    Eigen::MatrixX3d g0(nc, 3);
    for (int i = 0; i < nc; ++i) g0.row(i) = current.controlPoints().row(v * nc + i);
    // Keep a tiny pull to the current control points so undetermined ones stay put.
    const double damp = 1e-9 * (N.trace() / nc + 1e-300);
    N += damp * Eigen::MatrixXd::Identity(nc, nc);
    rhs += damp * g0;
    const Eigen::MatrixX3d g = N.ldlt().solve(rhs);
    if (!g.allFinite()) return;
    for (int i = 0; i < nc; ++i) G.row(v * nc + i) = g.row(i);
    fitted[v] = 1;
  });
  S.setControlPoints(G);
  return static_cast<int>(std::count(fitted.begin(), fitted.end(), 1));
}

// Fraction of the surface's area (tessellation, 4 cells per quad side) farther than h from every data
// point, through a grid of cells of size h over the data.
double uncoveredAreaFraction(const ManifoldSurface& S, const Eigen::MatrixX3d& D, double h) {
  const Tessellation T = tessellate(S, 4);
  const CellGrid grid(D, h);
  const Eigen::Index nv = T.mesh.nVertices();
  std::vector<char> covered(static_cast<std::size_t>(nv), 0);
  tbb::parallel_for(Eigen::Index(0), nv, [&](Eigen::Index v) {
    const Eigen::RowVector3d x = T.mesh.vertices.row(v);
    covered[v] = grid.anyInBlock(grid.cellOf(x), [&](int i) { return (D.row(i) - x).squaredNorm() <= h * h; });
  });
  double total = 0, uncovered = 0;
  for (const auto& f : T.mesh.faces) {
    const Eigen::Vector3d a = T.mesh.vertices.row(f[0]), b = T.mesh.vertices.row(f[1]), c = T.mesh.vertices.row(f[2]);
    const double A = 0.5 * (b - a).cross(c - a).norm();
    total += A;
    uncovered += A * static_cast<double>(3 - covered[f[0]] - covered[f[1]] - covered[f[2]]) / 3.0;
  }
  return total > 0 ? uncovered / total : 0.0;
}

}  // namespace

FitOptions denseScanOptions() {
  FitOptions o;
  o.surface.levels = 2;
  o.tangentWeight = 0.01;
  o.samplesPerVertex = 40;
  o.coarseTolerance = 0.03;
  o.level3Iterations = 1;
  return o;
}

LevelReport distanceStatistics(const Eigen::VectorXd& d) {
  LevelReport r;
  const Eigen::Index n = d.size();
  if (n == 0) return r;
  r.meanMm = d.mean();
  r.rmsMm = rms(d);
  r.maxMm = d.maxCoeff();
  std::vector<double> v(d.data(), d.data() + n);
  const std::size_t k = std::min<std::size_t>(v.size() - 1, static_cast<std::size_t>(std::ceil(0.95 * static_cast<double>(v.size()))) - 1);
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  r.p95Mm = v[k];
  const double nd = static_cast<double>(n);
  const double var = n > 1 ? (d.array() - r.meanMm).square().sum() / (nd - 1) : 0.0;
  r.ci95Mm = 1.96 * std::sqrt(var / nd);
  return r;
}

FitResult fitSurface(const Eigen::MatrixX3d& Dall, const Polyhedron& generator, const FitOptions& o) {
  const auto t0 = Clock::now();
  if (Dall.rows() < 20) CARPUS_THROW_INPUT("fit: ", Dall.rows(), " data points; a fit needs at least 20");
  for (Eigen::Index i = 0; i < Dall.rows(); ++i) {
    if (!Dall.row(i).allFinite()) CARPUS_THROW_INPUT("fit: data point ", i, " has a non-finite coordinate");
    if (beyondQueryRange(Dall.row(i)))
      CARPUS_THROW_INPUT("fit: data point ", i, " has a coordinate of magnitude ", Dall.row(i).cwiseAbs().maxCoeff(),
                         " mm, beyond 1e150 mm (its squared distances would overflow)");
  }
  if (!(o.grossOutlierFactor >= 0) || !std::isfinite(o.grossOutlierFactor))
    CARPUS_THROW_INPUT("fit: grossOutlierFactor must be a finite factor >= 0, got ", o.grossOutlierFactor);
  if (o.levels < 1 || o.levels > 3) CARPUS_THROW_INPUT("fit: levels must be 1, 2 or 3, got ", o.levels);
  if (o.maxIterations < 1) CARPUS_THROW_INPUT("fit: maxIterations must be >= 1");
  if (o.level3Iterations < 0) CARPUS_THROW_INPUT("fit: level3Iterations must be >= 0, got ", o.level3Iterations);
  if (!(o.tolerance > 0)) CARPUS_THROW_INPUT("fit: tolerance must be > 0");
  if (!(o.beta >= 0) || !(o.alphaC >= 0) || !(o.smoothness >= 0) || !(o.damping >= 0))
    CARPUS_THROW_INPUT("fit: beta, alphaC, smoothness and damping must be >= 0");
  if (!(o.tangentWeight > 0) || !(o.tangentWeight <= 1))
    CARPUS_THROW_INPUT("fit: tangentWeight must be in (0, 1], got ", o.tangentWeight);
  if (o.samplesPerVertex < 0) CARPUS_THROW_INPUT("fit: samplesPerVertex must be >= 0, got ", o.samplesPerVertex);
  if (!(o.coarseTolerance >= 0)) CARPUS_THROW_INPUT("fit: coarseTolerance must be >= 0");
  if (!(o.coherenceCell >= 0) || !std::isfinite(o.coherenceCell))
    CARPUS_THROW_INPUT("fit: coherenceCell must be a finite size >= 0 mm, got ", o.coherenceCell);
  if (!(o.alignTies >= 0) || !std::isfinite(o.alignTies))
    CARPUS_THROW_INPUT("fit: alignTies must be a finite fraction >= 0, got ", o.alignTies);
  for (Eigen::Index i = 0; i < o.dataBoundary.rows(); ++i)
    if (!o.dataBoundary.row(i).allFinite())
      CARPUS_THROW_INPUT("fit: data boundary point ", i, " has a non-finite coordinate");
  if (!(o.boundaryWeight >= 0) || !std::isfinite(o.boundaryWeight))
    CARPUS_THROW_INPUT("fit: boundaryWeight must be a finite weight >= 0, got ", o.boundaryWeight);
  if (o.coherenceMinPoints < 1) CARPUS_THROW_INPUT("fit: coherenceMinPoints must be >= 1, got ", o.coherenceMinPoints);
  const double extentAll = (Dall.colwise().maxCoeff() - Dall.colwise().minCoeff()).norm();
  if (!(extentAll > 0)) CARPUS_THROW_INPUT("fit: all data points coincide");

  FitResult res{ManifoldSurface::fromGenerator(generator, o.surface), Status::Success, {}, {}, {}, {}, {}, 0, 0, {}, 0, {}};
  ManifoldSurface& S = res.surface;
  auto report = [&](int level, int iterations, double seconds, const Projection& P) {
    LevelReport r = distanceStatistics(P.distance);
    r.level = level;
    r.iterations = iterations;
    r.seconds = seconds;
    res.levels.push_back(r);
    if (o.progress) {
      std::ostringstream os;
      os.precision(4);
      os << (level == 0 ? std::string("alignment") : "level " + std::to_string(level)) << ": " << iterations
         << " iterations, " << seconds << " s, mean " << r.meanMm << " mm, rms " << r.rmsMm << " mm, max " << r.maxMm
         << " mm";
      o.progress(os.str());
    }
  };

  // Flat or collinear data (e.g. one CT slice, or a wrongly read file): the surface can only fold flat
  // onto them. The fit goes on (a status and finite surface), with a warning that says so.
  {
    Eigen::Vector3d c;
    Eigen::Matrix3d U;
    double var;
    Eigen::Vector3d axisVariance;
    principalAxes(Dall, Eigen::VectorXd::Ones(Dall.rows()), c, U, var, &axisVariance);
    const Eigen::Vector3d spread = axisVariance.cwiseSqrt();  // RMS along each axis, largest first
    const double thinnest = spread.minCoeff() / spread.maxCoeff();
    if (thinnest < kFlatSpread) {
      const double middle = spread[1] / spread.maxCoeff();
      std::ostringstream os;
      os.precision(3);
      os << "the data are nearly " << (middle < kFlatSpread ? "collinear" : "flat") << " (principal spreads "
         << spread[0] << ", " << spread[1] << ", " << spread[2]
         << " mm): the surface can only fold flat onto them and encloses no volume";
      res.warnings.push_back(os.str());
    }
  }

  // P: the current projection. globalOnD: P is the global projection of all of D onto the current
  // S (after the alignment and at the end of each level), which a level fitting all of D starts from
  // instead of projecting again (the same S and D: the same result).
  Projection P;
  bool globalOnD = false;
  const CloudCore core = o.grossOutlierFactor > 0 ? cloudCore(Dall) : CloudCore{};
  if (o.align) {
    const auto ta = Clock::now();
    const Similarity sim = align(S, Dall, core, o, P);
    S.setGeneratorPositions(sim.apply(S.generatorPositions()));
    globalOnD = true;
    report(0, o.alignIterations, secondsSince(ta), P);
  }

  // Gross outliers (FitOptions::grossOutlierFactor): points farther from the aligned generator than
  // both the factor times the median distance and half the cloud's median radius. The levels fit the
  // other points (D); `final` and the per-point results cover every point.
  Eigen::MatrixX3d Dkept;
  std::vector<int> keptRows;
  if (o.grossOutlierFactor > 0) {
    if (!globalOnD) P = project(S, Dall, nullptr, o.threads);
    const double medianDistance = median(std::vector<double>(P.distance.data(), P.distance.data() + P.distance.size()));
    const double radius = core.medianRadius;
    const double limit = std::max(o.grossOutlierFactor * medianDistance, 0.5 * radius);
    std::vector<int> gross;
    for (Eigen::Index i = 0; i < Dall.rows(); ++i) {
      if (P.distance[i] > limit)
        gross.push_back(static_cast<int>(i));
      else
        keptRows.push_back(static_cast<int>(i));
    }
    std::ostringstream os;
    os.precision(3);
    if (!gross.empty() && gross.size() * 10 <= static_cast<std::size_t>(Dall.rows()) && keptRows.size() >= 20) {
      int farthest = gross.front();
      for (int i : gross)
        if (P.distance[i] > P.distance[farthest]) farthest = i;
      os << gross.size() << " of " << Dall.rows() << " points lie farther than " << limit
         << " mm from the aligned generator (" << o.grossOutlierFactor << " x the median distance " << medianDistance
         << " mm, at least half the cloud's median radius " << radius
         << " mm) and were left out of the fit as gross outliers (the farthest: point " << farthest << ", "
         << P.distance[farthest] << " mm); `final` still counts them";
      res.warnings.push_back(os.str());
      res.grossOutliers = std::move(gross);
      Dkept = rowsOf(Dall, keptRows);
      P = restrictRows(P, keptRows);
    } else if (!gross.empty()) {
      os << gross.size() << " of " << Dall.rows() << " points lie farther than " << limit
         << " mm from the aligned generator: "
         << (gross.size() * 10 > static_cast<std::size_t>(Dall.rows())
                 ? "too many to be gross outliers (at most 10%), so all are fitted; the generator may not match the data"
                 : "leaving them out would leave fewer than 20 points, so all are fitted");
      res.warnings.push_back(os.str());
    }
    globalOnD = true;  // P: the global projection of D (all points, or the kept ones)
  }
  const Eigen::MatrixX3d& D = Dkept.rows() > 0 ? Dkept : Dall;
  const double extent = (D.colwise().maxCoeff() - D.colwise().minCoeff()).norm();

  // The centroid constraints' target (robust scheme, FitOptions::shapePrior): the umbrella vectors of
  // the aligned generator's own surface, not zero.
  const bool shapePrior = o.scheme == Scheme::Robust && o.shapePrior;
  const Eigen::MatrixX3d generator0 = S.generatorPositions(), manifold0 = S.manifoldPositions();
  const std::vector<SurfacePoint> edgeSites =
      o.scheme == Scheme::Robust && o.boundaryWeight > 0 ? boundarySites(S, 4) : std::vector<SurfacePoint>{};
  std::unique_ptr<CellNeighbourhoods> cellsOfD;  // built by the first level that needs them for D
  for (int level = 1; level <= o.levels; ++level) {
    const auto tl = Clock::now();
    // The polyhedron levels have few unknowns: a spatially even subsample of the data fits them as
    // well as all of it, at a fraction of the cost; level 3 and every report use all points.
    const int nVertices = level == 1 ? S.topology().generator.nVertices() : S.topology().manifold.nVertices();
    // (No copy when the subsample would be all points: the level then starts from the global
    // projection of D that the previous level ended with.)
    Eigen::MatrixX3d subsample;
    std::vector<int> subsampleRows;
    const Eigen::Index subsampleSize = static_cast<Eigen::Index>(o.samplesPerVertex) * nVertices;
    if (level <= 2 && o.samplesPerVertex > 0 && D.rows() > subsampleSize) {
      subsampleRows = evenSubsampleRows(D, subsampleSize);
      subsample = rowsOf(D, subsampleRows);
    }
    const Eigen::MatrixX3d& Dl = subsample.rows() > 0 ? subsample : D;
    const Eigen::Index n = Dl.rows();
    // A subsample's rows of that global projection are its own global projection onto the same S: no
    // index build and no cold queries (one each for levels 1 and 2 of a subsampled fit).
    if (globalOnD && &Dl != &D) {
      P = restrictRows(P, subsampleRows);
    } else if (!globalOnD) {
      P = project(S, Dl, nullptr, o.threads);
    }
    globalOnD = false;
    // The coherent residuals' neighbourhoods, built once for all of D (levels 2 and 3 of a fit whose
    // level 2 fits every point share them).
    CellNeighbourhoods subsampleCells;
    if (o.scheme == Scheme::Robust && level >= 2 && o.coherenceCell > 0) {
      if (&Dl != &D)
        subsampleCells = cellNeighbourhoods(Dl, o.coherenceCell);
      else if (!cellsOfD)
        cellsOfD = std::make_unique<CellNeighbourhoods>(cellNeighbourhoods(D, o.coherenceCell));
    }
    const CellNeighbourhoods& cells = &Dl == &D && cellsOfD ? *cellsOfD : subsampleCells;
    // Progress measure: the RMS, or with robust weights the weighted RMS under the weights of the step
    // (spurious points that the weights rightly ignore must not make a good step look worse, and a
    // feature that the step finally reaches must count).
    const bool robust = o.scheme == Scheme::Robust && level >= 2;
    Eigen::VectorXd w = Eigen::VectorXd::Ones(n);
    auto progress = [&](const Eigen::VectorXd& d) {
      if (!robust) return rms(d);
      const double W = w.sum();
      return W > 0 ? std::sqrt(w.dot(d.cwiseAbs2()) / W) : rms(d);
    };
    // The polyhedron levels' regulariser, the same in every iteration of the level: c |L x|^2 with the
    // umbrella operator L, or with the shape prior c |L x - L x_0|^2 (the umbrella vectors of the
    // aligned generator's surface x_0 as the target instead of zero).
    Sparse polyReg;
    Eigen::MatrixX3d regTarget;
    if (level <= 2) {
      const PolyhedronTopology& T = level == 1 ? S.topology().generator : S.topology().manifold;
      const Sparse L = umbrella(T);
      const double c = o.beta * o.beta * static_cast<double>(n) / T.nVertices();
      polyReg = c * Sparse(L.transpose() * L);
      if (shapePrior) {
        const Eigen::MatrixX3d& X0 = level == 1 ? generator0 : manifold0;
        regTarget = c * (L.transpose() * (L * X0));
      }
    }
    double prevRms = progress(P.distance);
    int it = 0;
    bool converged = false;
    int patchesFitted = 0;
    SolveCache solveCache;  // the pattern and symbolic factorisation, shared by the level's iterations
    // Chord steps (FitOptions::chordSteps): fullStep = the step is taken again as a full solve (a
    // level-2 chord step that made the fit worse).
    bool fullStep = false;
    double lastChange = std::numeric_limits<double>::infinity();  // the last accepted step's, relative
    // Level 3 with a fixed number of steps (FitOptions::level3Iterations) ends as converged after them.
    const bool fixedSteps = level == 3 && o.level3Iterations > 0 && o.level3Iterations <= o.maxIterations;
    const int maxIterations = fixedSteps ? o.level3Iterations : o.maxIterations;
    for (it = 1; it <= maxIterations; ++it) {
      bool chordTaken = false;  // this iteration's step was a chord step
      const ManifoldSurface before = S;  // the step is undone if it makes the fit worse
      const Projection projectionBefore = P;
      // Robust weights from level 2 on: at level 1 large residuals are misfit of the coarse shape,
      // not outliers, and down-weighting them would keep those regions from being fitted.
      if (robust) {
        w = tukeyWeights(o.coherenceCell > 0 ? coherentResiduals(cells, P.signedDistance, o.coherenceMinPoints)
                                             : P.signedDistance,
                         o.tukey, o.minSigma);
        prevRms = progress(P.distance);
      }
      if (level == 3 && o.scheme == Scheme::Seed) {
        const int minPts = o.minPointsPerPatch > 0 ? o.minPointsPerPatch : S.options().grid * S.options().grid;
        patchesFitted = fitPatchesSeed(S, Dl, P, o, minPts);
      } else {
        // Point-to-plane on the polyhedron levels; level 3 stays point-to-point: its coupled x, y, z
        // system (3 x 25 unknowns per chart) costs ~10x more to factorise than three right-hand sides.
        const double tau = o.scheme == Scheme::Robust && level <= 2 ? o.tangentWeight : 1.0;
        // Chord steps with the factor of the level's last full solve. Level 3 after its first iteration
        // (its ~15k x 15k factorisation is most of an iteration; on dense scans the second step is
        // undone anyway, now at a sixth of the cost). Level 2 with point-to-plane residuals (the dense
        // preset) once a step changed the RMS by less than 20% (after the first, large, step the feet
        // move too far for the old matrix); a level-2 chord step that makes the fit worse is taken
        // again as a full solve. Not at a point-to-point level 2: on a sparse noise-free phantom lunate
        // the chord path re-weighted for 11 iterations instead of 6 and ended at a plain RMS of 0.053
        // instead of 0.049 mm (docs/fit.md). Level 1's system is tiny.
        const bool chordWanted = o.scheme == Scheme::Robust && o.chordSteps && it > 1 &&
                                 (level == 3 || (level == 2 && tau < 1.0 && !fullStep && lastChange < 0.2));
        // A level-2 chord step needs only the gradient: from control-point rows, lifted to the
        // vertices through the patch operators (chordStep), instead of the vertex rows.
        bool liftedRows = level == 2 && chordWanted && solveCache.factored;
        auto weightRows = [&](const SurfacePoint& f) {
          return level == 1 ? S.generatorVertexWeights(f)
                 : level == 2 && !liftedRows ? S.manifoldVertexWeights(f)
                                             : S.controlPointWeights(f);
        };
        std::vector<SparseWeights> rows(n);
        tbb::parallel_for(Eigen::Index(0), n, [&](Eigen::Index r) { rows[r] = weightRows(P.feet[r]); });
        Eigen::MatrixX3d X;
        Sparse patchReg;  // level 3: the thin-plate term of the fitted patches
        std::vector<int> freeIndex;
        int nFree = 0;
        if (level <= 2) {
          const PolyhedronTopology& T = level == 1 ? S.topology().generator : S.topology().manifold;
          X = level == 1 ? S.generatorPositions() : S.manifoldPositions();
          freeIndex.resize(T.nVertices());
          std::iota(freeIndex.begin(), freeIndex.end(), 0);
          nFree = T.nVertices();
        } else {
          const int m = S.options().grid, nc = m * m;
          X = S.controlPoints();
          patchesFitted = 0;  // this iteration's (the report's is the last iteration's)
          // Patches with too little data stay as they are.
          std::vector<int> count(S.nCharts(), 0);
          for (Eigen::Index r = 0; r < n; ++r) {
            int last = -1;
            for (const auto& [i, a] : rows[r])
              if (i / nc != last) {
                last = i / nc;
                ++count[last];
              }
          }
          const int minPts = o.minPointsPerPatch > 0 ? o.minPointsPerPatch : nc;
          freeIndex.assign(static_cast<std::size_t>(S.nCharts()) * nc, -1);
          const Eigen::MatrixXd TP = controlGridThinPlate(m);
          std::vector<Triplet> rt;
          for (int c = 0; c < S.nCharts(); ++c) {
            if (count[c] < minPts) continue;
            ++patchesFitted;
            for (int i = 0; i < nc; ++i) freeIndex[c * nc + i] = nFree++;
            const double lambda = o.smoothness * count[c] / nc;
            for (int i = 0; i < nc; ++i)
              for (int j = 0; j < nc; ++j)
                if (TP(i, j) != 0) rt.emplace_back(c * nc + i, c * nc + j, lambda * TP(i, j));
          }
          patchReg.resize(S.nCharts() * nc, S.nCharts() * nc);
          patchReg.setFromTriplets(rt.begin(), rt.end());
          if (nFree == 0) {  // no patch has enough data: level 3 takes no (further) step
            --it;
            std::ostringstream os;
            if (it == 0)
              os << "level 3 fitted no patch: ";
            else
              os << "level 3 stopped after " << it << " iterations: ";
            os << "none has the " << minPts << " data points a patch needs (" << n << " points over " << S.nCharts()
               << " patches)" << (it == 0 ? "; the surface is level 2's" : "");
            res.warnings.push_back(os.str());
            converged = true;
            break;
          }
        }
        // Open boundary (robust scheme): rows that pull the boundary curve to the nearest data, so
        // that an open end stops at the outermost slice instead of extending beyond it.
        const Eigen::MatrixX3d* target = &Dl;
        const std::vector<SurfacePoint>* feet = &P.feet;
        const Eigen::MatrixX3d* normals = &P.normals;
        const Eigen::VectorXd* weights = &w;
        Eigen::MatrixX3d Db, Nb;
        std::vector<SurfacePoint> Fb;
        Eigen::VectorXd Wb;
        if (!edgeSites.empty()) {
          const BoundaryRows br = boundaryRows(S, edgeSites, o.dataBoundary.rows() > 0 ? o.dataBoundary : Dl);
          const Eigen::Index m = static_cast<Eigen::Index>(edgeSites.size());
          Db.resize(n + m, 3);
          Db << Dl, br.targets;
          Nb.resize(n + m, 3);
          Nb << P.normals, br.directions;
          Wb.resize(n + m);
          Wb << w, Eigen::VectorXd::Constant(m, o.boundaryWeight * static_cast<double>(n) / static_cast<double>(m));
          Fb = P.feet;
          Fb.insert(Fb.end(), edgeSites.begin(), edgeSites.end());
          for (const SurfacePoint& e : edgeSites) rows.push_back(weightRows(e));
          target = &Db;
          feet = &Fb;
          normals = &Nb;
          weights = &Wb;
        }
        const double mu = o.scheme == Scheme::Robust ? o.damping : 0.0;
        const Sparse& reg = level <= 2 ? polyReg : patchReg;
        const Eigen::MatrixX3d* rr = level <= 2 && shapePrior ? &regTarget : nullptr;
        const bool chord = chordWanted && chordStep(rows, *normals, tau, *weights, *target, reg, freeIndex, nFree, X,
                                                    solveCache, rr, liftedRows ? &S : nullptr);
        if (!chord && liftedRows) {  // no chord step after all: the full solve needs the vertex rows
          liftedRows = false;
          tbb::parallel_for(std::size_t(0), rows.size(), [&](std::size_t r) {
            rows[r] = weightRows(r < static_cast<std::size_t>(n) ? P.feet[r] : edgeSites[r - static_cast<std::size_t>(n)]);
          });
        }
        if (!chord && (nFree == 0 || !solveLevel(rows, *feet, *normals, tau, *weights, *target, reg, mu, freeIndex, nFree, X,
                                      solveCache, rr))) {
          res.status = Status::NumericalIssue;
          res.message = "level " + std::to_string(level) + ": the least-squares system could not be solved";
          break;
        }
        chordTaken = chord;
        fullStep = false;
        if (level == 1) S.setGeneratorPositions(X);
        else if (level == 2) S.setManifoldPositions(X);
        else S.setControlPoints(ControlPoints(X));
      }
      P = project(S, Dl, &P.feet, o.threads);
      const double now = progress(P.distance);
      if (!std::isfinite(now)) {
        res.status = Status::NumericalIssue;
        res.message = "level " + std::to_string(level) + ": non-finite distances";
        break;
      }
      const bool worse = now > prevRms * (1 + 1e-9);
      if (worse && chordTaken && level == 2) {
        S = before;
        P = projectionBefore;
        fullStep = true;
        --it;  // the same iteration again, as a full solve (the weights come out the same from P)
        continue;
      }
      if (worse) {
        // Worse than before (e.g. a fold pulled by re-weighted data): keep the previous surface and
        // end this level.
        S = before;
        P = projectionBefore;
        converged = true;
        break;
      }
      const double change = std::abs(prevRms - now);
      lastChange = change / std::max(now, 1e-300);
      prevRms = now;
      // A level that another level follows only has to bring the surface into that level's basin.
      const double tol = level < o.levels ? std::max(o.tolerance, o.coarseTolerance) : o.tolerance;
      if (change <= tol * std::max(now, 1e-9)) {
        converged = true;
        break;
      }
    }
    if (res.status == Status::NumericalIssue) break;
    // A global projection at the end of each level (warm starts may miss a jump to another sheet),
    // warm-started from the last iteration's feet where the level fitted all of D (the same global
    // answers, or closer; 35 -> 21 ms for a 20k-point capitate).
    if (&Dl == &D && P.feet.size() == static_cast<std::size_t>(D.rows())) {
      P = project(S, D, &P.feet, o.threads, true);
    } else {
      P = project(S, D, nullptr, o.threads);
    }
    globalOnD = true;
    if (fixedSteps && it > maxIterations) converged = true;
    report(level, std::min(it, maxIterations), secondsSince(tl), P);
    res.levels.back().patchesFitted = patchesFitted;
    if (!converged && res.status != Status::NumericalIssue) {
      res.status = Status::NoConvergence;
      res.message = "level " + std::to_string(level) + " reached " + std::to_string(o.maxIterations) +
                    " iterations before the RMS change fell below the tolerance";
    }
  }
  if (Dkept.rows() > 0) {
    // The gross outliers' own distances to the final surface, with the fitted points' in data order.
    // After a failed solve the surface may not be finite: their distances are then infinite and their
    // feet invalid (the status says the fit failed).
    res.distances.resize(Dall.rows());
    res.feet.resize(static_cast<std::size_t>(Dall.rows()));
    for (std::size_t k = 0; k < keptRows.size(); ++k) {
      res.distances[keptRows[k]] = P.distance[static_cast<Eigen::Index>(k)];
      res.feet[static_cast<std::size_t>(keptRows[k])] = P.feet[k];
    }
    const bool usable = res.status != Status::NumericalIssue && S.controlPoints().allFinite();
    const Projection G = usable ? project(S, rowsOf(Dall, res.grossOutliers), nullptr, o.threads) : Projection{};
    for (std::size_t k = 0; k < res.grossOutliers.size(); ++k) {
      const int row = res.grossOutliers[k];
      res.distances[row] = usable ? G.distance[static_cast<Eigen::Index>(k)] : std::numeric_limits<double>::infinity();
      res.feet[static_cast<std::size_t>(row)] = usable ? G.feet[k] : SurfacePoint{};
    }
  } else {
    res.distances = P.distance;
    res.feet = P.feet;
  }
  res.final = distanceStatistics(res.distances);
  res.final.level = o.levels;
  if (S.controlPoints().allFinite()) {
    // 8% of the diagonal: more than the half-width of a cap parallel to CT slices 1 mm apart (the
    // phantom torus's flat top, 9% of its surface, lies within 5% of the diagonal but not within 8%).
    res.uncoveredDistanceMm = 0.08 * extent;
    res.uncoveredFraction = uncoveredAreaFraction(S, D, res.uncoveredDistanceMm);
    if (res.uncoveredFraction > 0.01) {
      std::ostringstream os;
      os.precision(3);
      os << 100 * res.uncoveredFraction << "% of the fitted surface lies farther than " << res.uncoveredDistanceMm
         << " mm from every data point: data are missing there, or the generator's topology (genus "
         << generator.topology.genus() << ", " << generator.topology.nBoundaryLoops()
         << " boundary loops) does not match the bone's";
      res.warnings.push_back(os.str());
    }
  }
  res.seconds = secondsSince(t0);
  // The final report's iterations and seconds: the fitted levels' together, and the whole fit's.
  res.final.iterations = 0;
  for (const LevelReport& l : res.levels)
    if (l.level > 0) res.final.iterations += l.iterations;
  res.final.seconds = res.seconds;
  if (!res.levels.empty() && res.levels.back().level == 3) res.final.patchesFitted = res.levels.back().patchesFitted;
  if (!S.controlPoints().allFinite()) {
    res.status = Status::NumericalIssue;
    res.message = "the fitted control points are not finite";
  }
  return res;
}

}  // namespace carpus::fit
