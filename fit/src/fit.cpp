#include "carpus/fit/fit.h"

#include <Eigen/Dense>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <sstream>
#include <tbb/parallel_for.h>

#include "carpus/surface/closest_point.h"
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

Projection project(const ManifoldSurface& S, const Eigen::MatrixX3d& D, const std::vector<SurfacePoint>* seeds,
                   int threads) {
  SurfaceQueryOptions qo;
  qo.resolution = 3;
  qo.buildIndex = seeds == nullptr;
  const SurfaceQuery Q(S, qo);
  const std::vector<ClosestPoint> cp = seeds ? Q.closestPointsFrom(D, *seeds, threads) : Q.closestPoints(D, threads);
  Projection P;
  const Eigen::Index n = D.rows();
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

double rms(const Eigen::VectorXd& d) { return d.size() ? std::sqrt(d.squaredNorm() / static_cast<double>(d.size())) : 0.0; }

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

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

// One regularised, weighted, damped least-squares solve over `nDof` unknown points:
// min sum_r w_r |sum_i a_ri x_i - d_r|^2 + x^T Reg x + mu |x - x0|^2, with fixed DOFs (free[i] < 0)
// moved to the right-hand side. Returns false when the factorisation fails.
bool solveLevel(const std::vector<SparseWeights>& rows, const Eigen::VectorXd& w, const Eigen::MatrixX3d& D,
                const Sparse& reg, double mu, const std::vector<int>& freeIndex, int nFree, Eigen::MatrixX3d& X) {
  std::vector<Triplet> t;
  std::size_t total = 0;
  for (const auto& r : rows) total += r.size();
  t.reserve(total);
  Eigen::MatrixX3d rhsFixed = Eigen::MatrixX3d::Zero(static_cast<Eigen::Index>(rows.size()), 3);
  for (std::size_t r = 0; r < rows.size(); ++r)
    for (const auto& [i, a] : rows[r]) {
      const int f = freeIndex[i];
      if (f >= 0)
        t.emplace_back(static_cast<int>(r), f, a);
      else
        rhsFixed.row(static_cast<Eigen::Index>(r)) += a * X.row(i);
    }
  Sparse A(static_cast<Eigen::Index>(rows.size()), nFree);
  A.setFromTriplets(t.begin(), t.end());
  const Sparse At = A.transpose() * w.asDiagonal();
  Sparse N = At * A;
  Eigen::MatrixX3d x0(nFree, 3);
  for (std::size_t i = 0; i < freeIndex.size(); ++i)
    if (freeIndex[i] >= 0) x0.row(freeIndex[i]) = X.row(static_cast<Eigen::Index>(i));
  Eigen::MatrixX3d rhs = At * (D - rhsFixed);
  if (reg.nonZeros() > 0) {
    // Regulariser over all DOFs restricted to the free ones: fixed DOFs contribute -Reg_ff' x_fixed.
    std::vector<Triplet> rt;
    for (int k = 0; k < reg.outerSize(); ++k)
      for (Sparse::InnerIterator it(reg, k); it; ++it) {
        const int fi = freeIndex[it.row()], fj = freeIndex[it.col()];
        if (fi >= 0 && fj >= 0)
          rt.emplace_back(fi, fj, it.value());
        else if (fi >= 0)
          rhs.row(fi) -= it.value() * X.row(it.col());
      }
    Sparse R(nFree, nFree);
    R.setFromTriplets(rt.begin(), rt.end());
    N += R;
  }
  double meanDiag = 0;
  for (int i = 0; i < nFree; ++i) meanDiag += N.coeff(i, i);
  meanDiag = nFree ? meanDiag / nFree : 1.0;
  const double damp = std::max(mu * meanDiag, 1e-12 * meanDiag + 1e-300);
  Sparse I(nFree, nFree);
  I.setIdentity();
  N += damp * I;
  rhs += damp * x0;
  Eigen::SimplicialLDLT<Sparse> solver;
  solver.compute(N);
  if (solver.info() != Eigen::Success) return false;
  const Eigen::MatrixX3d x = solver.solve(rhs);
  if (solver.info() != Eigen::Success || !x.allFinite()) return false;
  for (std::size_t i = 0; i < freeIndex.size(); ++i)
    if (freeIndex[i] >= 0) X.row(static_cast<Eigen::Index>(i)) = x.row(freeIndex[i]);
  return true;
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

struct Similarity {
  double s = 1;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  Eigen::MatrixX3d apply(const Eigen::MatrixX3d& X) const {
    return ((s * X * R.transpose()).rowwise() + t.transpose());
  }
};

// Principal axes of a point set (columns sorted by decreasing variance), centroid, variance sum.
void principalAxes(const Eigen::MatrixX3d& X, const Eigen::VectorXd& weights, Eigen::Vector3d& c, Eigen::Matrix3d& U,
                   double& var) {
  const double W = weights.sum();
  c = (X.transpose() * weights) / W;
  const Eigen::MatrixX3d Y = X.rowwise() - c.transpose();
  const Eigen::Matrix3d C = Y.transpose() * weights.asDiagonal() * Y / W;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(C);
  U.col(0) = es.eigenvectors().col(2);
  U.col(1) = es.eigenvectors().col(1);
  U.col(2) = U.col(0).cross(U.col(1));
  var = C.trace();
}

// Initial alignment: principal axes + scale (4 right-handed sign choices), then trimmed similarity ICP.
Similarity align(const ManifoldSurface& S, const Eigen::MatrixX3d& D, const FitOptions& o) {
  SurfaceQueryOptions qo;
  qo.resolution = 3;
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
  principalAxes(D, Eigen::VectorXd::Ones(D.rows()), cd, Ud, vd);
  const double s0 = std::sqrt(vd / vg);
  const int n = static_cast<int>(D.rows());
  // Subsample for the multi-start.
  const int stride = std::max(1, n / 3000);
  Eigen::MatrixX3d Dsub((n + stride - 1) / stride, 3);
  for (int i = 0, k = 0; i < n; i += stride) Dsub.row(k++) = D.row(i);

  auto icp = [&](Similarity sim, const Eigen::MatrixX3d& data, int iterations, double* outRms) {
    double err = 0;
    for (int it = 0; it < iterations; ++it) {
      // Data into the generator frame: y = R^T (d - t) / s.
      const Eigen::MatrixX3d Y = ((data.rowwise() - sim.t.transpose()) * sim.R) / sim.s;
      const auto cp = Q.closestPoints(Y, o.threads);
      std::vector<std::pair<double, int>> byDist(cp.size());
      for (std::size_t i = 0; i < cp.size(); ++i) byDist[i] = {cp[i].distance, static_cast<int>(i)};
      std::sort(byDist.begin(), byDist.end());
      const std::size_t keep = std::max<std::size_t>(6, byDist.size() * 9 / 10);
      Eigen::MatrixX3d Qp(keep, 3), Dp(keep, 3);
      double sum = 0;
      for (std::size_t k = 0; k < keep; ++k) {
        Qp.row(k) = cp[byDist[k].second].position.transpose();
        Dp.row(k) = data.row(byDist[k].second);
        sum += byDist[k].first * byDist[k].first;
      }
      err = std::sqrt(sum / static_cast<double>(keep)) * sim.s;
      umeyama(Qp, Dp, sim.s, sim.R, sim.t);
    }
    if (outRms) *outRms = err;
    return sim;
  };

  Similarity best;
  double bestErr = std::numeric_limits<double>::infinity();
  const double signs[4][3] = {{1, 1, 1}, {1, -1, -1}, {-1, 1, -1}, {-1, -1, 1}};
  for (const auto& sg : signs) {
    Similarity sim;
    sim.s = s0;
    sim.R = Ud * Eigen::Vector3d(sg[0], sg[1], sg[2]).asDiagonal() * Ug.transpose();
    sim.t = cd - s0 * sim.R * cg;
    double err;
    sim = icp(sim, Dsub, 5, &err);
    if (err < bestErr) {
      bestErr = err;
      best = sim;
    }
  }
  return icp(best, D, std::max(1, o.alignIterations), nullptr);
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

}  // namespace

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

FitResult fitSurface(const Eigen::MatrixX3d& D, const Polyhedron& generator, const FitOptions& o) {
  const auto t0 = Clock::now();
  if (D.rows() < 20) CARPUS_THROW_INPUT("fit: ", D.rows(), " data points; a fit needs at least 20");
  for (Eigen::Index i = 0; i < D.rows(); ++i)
    if (!D.row(i).allFinite()) CARPUS_THROW_INPUT("fit: data point ", i, " has a non-finite coordinate");
  if (o.levels < 1 || o.levels > 3) CARPUS_THROW_INPUT("fit: levels must be 1, 2 or 3, got ", o.levels);
  if (o.maxIterations < 1) CARPUS_THROW_INPUT("fit: maxIterations must be >= 1");
  if (!(o.tolerance > 0)) CARPUS_THROW_INPUT("fit: tolerance must be > 0");
  if (!(o.beta >= 0) || !(o.alphaC >= 0) || !(o.smoothness >= 0) || !(o.damping >= 0))
    CARPUS_THROW_INPUT("fit: beta, alphaC, smoothness and damping must be >= 0");
  const double extent = (D.colwise().maxCoeff() - D.colwise().minCoeff()).norm();
  if (!(extent > 0)) CARPUS_THROW_INPUT("fit: all data points coincide");

  FitResult res{ManifoldSurface::fromGenerator(generator, o.surface), Status::Success, {}, {}, {}, {}, {}, 0};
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

  if (o.align) {
    const auto ta = Clock::now();
    const Similarity sim = align(S, D, o);
    S.setGeneratorPositions(sim.apply(S.generatorPositions()));
    report(0, o.alignIterations, secondsSince(ta), project(S, D, nullptr, o.threads));
  }

  const Eigen::Index n = D.rows();
  Projection P;
  for (int level = 1; level <= o.levels; ++level) {
    const auto tl = Clock::now();
    P = project(S, D, nullptr, o.threads);
    double prevRms = rms(P.distance);
    int it = 0;
    bool converged = false;
    int patchesFitted = 0;
    for (it = 1; it <= o.maxIterations; ++it) {
      const ManifoldSurface before = S;  // the step is undone if it makes the fit worse
      const Projection projectionBefore = P;
      Eigen::VectorXd w = Eigen::VectorXd::Ones(n);
      // Robust weights from level 2 on: at level 1 large residuals are misfit of the coarse shape,
      // not outliers, and down-weighting them would keep those regions from being fitted.
      if (o.scheme == Scheme::Robust && level >= 2) w = tukeyWeights(P.signedDistance, o.tukey, o.minSigma);
      if (level == 3 && o.scheme == Scheme::Seed) {
        const int minPts = o.minPointsPerPatch > 0 ? o.minPointsPerPatch : S.options().grid * S.options().grid;
        patchesFitted = fitPatchesSeed(S, D, P, o, minPts);
      } else {
        std::vector<SparseWeights> rows(n);
        tbb::parallel_for(Eigen::Index(0), n, [&](Eigen::Index r) {
          rows[r] = level == 1 ? S.generatorVertexWeights(P.feet[r])
                    : level == 2 ? S.manifoldVertexWeights(P.feet[r])
                                 : S.controlPointWeights(P.feet[r]);
        });
        Eigen::MatrixX3d X;
        Sparse reg;
        std::vector<int> freeIndex;
        int nFree = 0;
        const double perPoint = static_cast<double>(n);
        if (level <= 2) {
          const PolyhedronTopology& T = level == 1 ? S.topology().generator : S.topology().manifold;
          X = level == 1 ? S.generatorPositions() : S.manifoldPositions();
          const Sparse L = umbrella(T);
          reg = (o.beta * o.beta * perPoint / T.nVertices()) * Sparse(L.transpose() * L);
          freeIndex.resize(T.nVertices());
          std::iota(freeIndex.begin(), freeIndex.end(), 0);
          nFree = T.nVertices();
        } else {
          const int m = S.options().grid, nc = m * m;
          X = S.controlPoints();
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
          reg.resize(S.nCharts() * nc, S.nCharts() * nc);
          reg.setFromTriplets(rt.begin(), rt.end());
        }
        const double mu = o.scheme == Scheme::Robust ? o.damping : 0.0;
        if (nFree == 0 || !solveLevel(rows, w, D, reg, mu, freeIndex, nFree, X)) {
          res.status = Status::NumericalIssue;
          res.message = "level " + std::to_string(level) + ": the least-squares system could not be solved";
          break;
        }
        if (level == 1) S.setGeneratorPositions(X);
        else if (level == 2) S.setManifoldPositions(X);
        else S.setControlPoints(ControlPoints(X));
      }
      P = project(S, D, &P.feet, o.threads);
      const double now = rms(P.distance);
      if (!std::isfinite(now)) {
        res.status = Status::NumericalIssue;
        res.message = "level " + std::to_string(level) + ": non-finite distances";
        break;
      }
      if (now > prevRms * (1 + 1e-9)) {
        // Worse than before (e.g. a fold pulled by re-weighted data): keep the previous surface and
        // end this level.
        S = before;
        P = projectionBefore;
        converged = true;
        break;
      }
      const double change = std::abs(prevRms - now);
      prevRms = now;
      if (change <= o.tolerance * std::max(now, 1e-9)) {
        converged = true;
        break;
      }
    }
    if (res.status == Status::NumericalIssue) break;
    // A global projection at the end of each level (warm starts may miss a jump to another sheet).
    P = project(S, D, nullptr, o.threads);
    report(level, std::min(it, o.maxIterations), secondsSince(tl), P);
    res.levels.back().patchesFitted = patchesFitted;
    if (!converged && res.status != Status::NumericalIssue) {
      res.status = Status::NoConvergence;
      res.message = "level " + std::to_string(level) + " reached " + std::to_string(o.maxIterations) +
                    " iterations before the RMS change fell below the tolerance";
    }
  }
  res.final = distanceStatistics(P.distance);
  res.final.level = o.levels;
  res.distances = P.distance;
  res.feet = P.feet;
  res.seconds = secondsSince(t0);
  if (!S.controlPoints().allFinite()) {
    res.status = Status::NumericalIssue;
    res.message = "the fitted control points are not finite";
  }
  return res;
}

}  // namespace carpus::fit
