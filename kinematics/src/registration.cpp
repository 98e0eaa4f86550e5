#include "carpus/kinematics/registration.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <Eigen/Dense>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <memory>
#include <numeric>
#include <vector>

#include "carpus/surface/point_tree.h"

namespace carpus::kinematics {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr int kBlock = 256;  // fixed reduction blocks: sums do not depend on the thread count

// ---------------------------------------------------------------------------------------------
// Fixed-block parallel loop: fn(begin, end, block) for the blocks of [0, n).
template <typename Fn>
void forBlocks(int n, int threads, Fn&& fn) {
  const int nBlocks = (n + kBlock - 1) / kBlock;
  auto body = [&](int b) { fn(b * kBlock, std::min(n, (b + 1) * kBlock), b); };
  if (threads == 1 || nBlocks <= 1) {
    for (int b = 0; b < nBlocks; ++b) body(b);
    return;
  }
  auto run = [&] {
    tbb::parallel_for(tbb::blocked_range<int>(0, nBlocks, 1), [&](const tbb::blocked_range<int>& r) {
      for (int b = r.begin(); b < r.end(); ++b) body(b);
    });
  };
  if (threads <= 0) {
    run();
  } else {
    tbb::task_arena arena(threads);
    arena.execute(run);
  }
}

// ---------------------------------------------------------------------------------------------
// Reference data derived from the SurfaceQuery's tessellation.
struct Reference {
  const SurfaceQuery& query;
  const Eigen::MatrixX3d& vertices;
  const Eigen::MatrixX3d& normals;
  const std::vector<SurfacePoint>& sites;
  PointTree tree;
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();  // area-weighted
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  double radius = 1;  // robust radius: median distance of the vertices to their coordinate-wise median

  explicit Reference(const SurfaceQuery& q)
      : query(q),
        vertices(q.tessellation().mesh.vertices),
        normals(q.tessellation().mesh.normals),
        sites(q.tessellation().sites),
        tree(q.tessellation().mesh.vertices) {}
};

Eigen::Vector3d coordinateMedian(const Eigen::MatrixX3d& P) {
  Eigen::Vector3d m;
  std::vector<double> v(static_cast<std::size_t>(P.rows()));
  for (int c = 0; c < 3; ++c) {
    for (Eigen::Index i = 0; i < P.rows(); ++i) v[i] = P(i, c);
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    m[c] = v[v.size() / 2];
  }
  return m;
}

double robustRadius(const Eigen::MatrixX3d& P) {
  const Eigen::Vector3d m = coordinateMedian(P);
  std::vector<double> d(static_cast<std::size_t>(P.rows()));
  for (Eigen::Index i = 0; i < P.rows(); ++i) d[i] = (P.row(i).transpose() - m).norm();
  std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
  return d[d.size() / 2];
}

// Area-weighted centroid and covariance of the tessellated surface (exact for the triangles:
// integral of x x^T over a triangle = A/12 (a a^T + b b^T + c c^T + s s^T), s = a + b + c).
void surfaceMoments(const PolygonMesh& mesh, Eigen::Vector3d& centroid, Eigen::Matrix3d& covariance) {
  const Eigen::Vector3d o = mesh.vertices.colwise().mean().transpose();
  double area = 0;
  Eigen::Vector3d first = Eigen::Vector3d::Zero();
  Eigen::Matrix3d second = Eigen::Matrix3d::Zero();
  for (const auto& f : mesh.faces) {
    for (std::size_t k = 1; k + 1 < f.size(); ++k) {
      const Eigen::Vector3d a = mesh.vertices.row(f[0]).transpose() - o;
      const Eigen::Vector3d b = mesh.vertices.row(f[k]).transpose() - o;
      const Eigen::Vector3d c = mesh.vertices.row(f[k + 1]).transpose() - o;
      const double A = 0.5 * (b - a).cross(c - a).norm();
      const Eigen::Vector3d s = a + b + c;
      area += A;
      first += A / 3.0 * s;
      second += A / 12.0 * (a * a.transpose() + b * b.transpose() + c * c.transpose() + s * s.transpose());
    }
  }
  if (!(area > 0)) {
    centroid = o;
    covariance.setZero();
    return;
  }
  const Eigen::Vector3d m = first / area;
  centroid = o + m;
  covariance = second / area - m * m.transpose();
}

// Eigenvectors by decreasing eigenvalue (long axis first), right-handed.
Eigen::Matrix3d principalAxes(const Eigen::Matrix3d& covariance) {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(covariance);
  Eigen::Matrix3d E;
  for (int k = 0; k < 3; ++k) E.col(k) = es.eigenvectors().col(2 - k);
  if (E.determinant() < 0) E.col(2) = -E.col(2);
  return E;
}

// ---------------------------------------------------------------------------------------------
// Per-point residual data of one evaluation.
struct Evaluation {
  Eigen::MatrixX3d q;      // G p
  Eigen::VectorXd r;       // residual (signed distance), mm
  Eigen::MatrixX3d grad;   // d r / d q (unit)
  // Foot of each point with the surface's model there (FootModel): the next evaluation's seeds,
  // which then need no surface evaluation at the seed.
  std::vector<FootModel> feet;
  std::vector<ClosestPoint> cps;  // smooth stage only
  std::vector<int> vertex;        // nearest tessellation vertex of each point (search hints)
};

struct Step {
  Eigen::Vector3d omega = Eigen::Vector3d::Zero();
  Eigen::Vector3d v = Eigen::Vector3d::Zero();  // motion of the centre
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  bool degenerate = false;
  int usedPoints = 0;
};

double lossTuning(const RegistrationOptions& o) {
  if (o.lossTuning > 0) return o.lossTuning;
  return o.loss == RobustLoss::Huber ? 1.345 : 4.685;
}

struct RobustStats {
  double sigma = 0;
  double trim = kInf;  // |r| threshold of the trimmed fraction
};

RobustStats robustStats(const Eigen::VectorXd& r, const RegistrationOptions& o, std::vector<double>& scratch) {
  const std::size_t n = static_cast<std::size_t>(r.size());
  scratch.resize(n);
  for (std::size_t i = 0; i < n; ++i) scratch[i] = std::abs(r[static_cast<Eigen::Index>(i)]);
  RobustStats s;
  std::nth_element(scratch.begin(), scratch.begin() + n / 2, scratch.end());
  s.sigma = std::max(1.4826 * scratch[n / 2], o.minSigmaMm);
  const std::size_t keep = std::min(n, std::max<std::size_t>(1, static_cast<std::size_t>(std::ceil(o.trimFraction * static_cast<double>(n)))));
  if (keep < n) {
    std::nth_element(scratch.begin(), scratch.begin() + (keep - 1), scratch.end());
    s.trim = scratch[keep - 1];
  }
  return s;
}

void robustWeights(const Eigen::VectorXd& r, const RegistrationOptions& o, const RobustStats& s,
                   Eigen::VectorXd& w) {
  const double c = lossTuning(o) * s.sigma;
  w.resize(r.size());
  for (Eigen::Index i = 0; i < r.size(); ++i) {
    const double a = std::abs(r[i]);
    if (a > s.trim) {
      w[i] = 0;
      continue;
    }
    switch (o.loss) {
      case RobustLoss::None: w[i] = 1; break;
      case RobustLoss::Huber: w[i] = a <= c ? 1.0 : c / a; break;
      case RobustLoss::Tukey: {
        if (a >= c) {
          w[i] = 0;
        } else {
          const double u = 1 - (a / c) * (a / c);
          w[i] = u * u;
        }
        break;
      }
    }
  }
}

// Trimmed RMS: RMS of the best trimFraction of |r|.
double trimmedRms(const Eigen::VectorXd& r, double trimFraction, std::vector<double>& scratch) {
  const std::size_t n = static_cast<std::size_t>(r.size());
  scratch.resize(n);
  for (std::size_t i = 0; i < n; ++i) scratch[i] = r[static_cast<Eigen::Index>(i)] * r[static_cast<Eigen::Index>(i)];
  const std::size_t keep = std::min(n, std::max<std::size_t>(1, static_cast<std::size_t>(std::ceil(trimFraction * static_cast<double>(n)))));
  std::nth_element(scratch.begin(), scratch.begin() + (keep - 1), scratch.end());
  double s = 0;
  for (std::size_t i = 0; i < keep; ++i) s += scratch[i];
  return std::sqrt(s / static_cast<double>(keep));
}

// Gauss-Newton / point-to-plane step about the centroid of q: minimises
// sum w_i (r_i + grad_i . (omega x (q_i - c) + v))^2 (rotation columns scaled by `length`).
Step solveStep(const Evaluation& e, const Eigen::VectorXd& w, double length, int threads) {
  const int n = static_cast<int>(e.q.rows());
  Step step;
  step.centre = e.q.colwise().mean().transpose();
  const int nBlocks = (n + kBlock - 1) / kBlock;
  std::vector<Eigen::Matrix<double, 6, 6>> As(nBlocks);
  std::vector<Eigen::Matrix<double, 6, 1>> bs(nBlocks);
  std::vector<int> counts(nBlocks, 0);
  const double inv = 1.0 / length;
  forBlocks(n, threads, [&](int begin, int end, int b) {
    Eigen::Matrix<double, 6, 6> A = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix<double, 6, 1> g = Eigen::Matrix<double, 6, 1>::Zero();
    int count = 0;
    for (int i = begin; i < end; ++i) {
      const double wi = w[i];
      if (wi <= 0) continue;
      ++count;
      const Eigen::Vector3d d = e.grad.row(i).transpose();
      const Eigen::Vector3d x = e.q.row(i).transpose() - step.centre;
      Eigen::Matrix<double, 6, 1> J;
      J.head<3>() = inv * x.cross(d);
      J.tail<3>() = d;
      A.selfadjointView<Eigen::Upper>().rankUpdate(J, wi);
      g += (wi * e.r[i]) * J;
    }
    As[b] = A;
    bs[b] = g;
    counts[b] = count;
  });
  Eigen::Matrix<double, 6, 6> A = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 1> g = Eigen::Matrix<double, 6, 1>::Zero();
  for (int b = 0; b < nBlocks; ++b) {
    A += As[b];
    g += bs[b];
    step.usedPoints += counts[b];
  }
  A = A.selfadjointView<Eigen::Upper>();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> es(A);
  const auto& lambda = es.eigenvalues();
  const double lmax = lambda[5];
  if (!(lmax > 0) || !A.allFinite() || !g.allFinite()) {
    step.degenerate = true;
    return step;
  }
  Eigen::Matrix<double, 6, 1> y = es.eigenvectors().transpose() * (-g);
  for (int k = 0; k < 6; ++k) {
    if (lambda[k] <= 1e-9 * lmax) {
      y[k] = 0;
      step.degenerate = true;
    } else {
      y[k] /= lambda[k];
    }
  }
  const Eigen::Matrix<double, 6, 1> x = es.eigenvectors() * y;
  step.omega = inv * x.head<3>();
  step.v = x.tail<3>();
  return step;
}

// G <- S G with S x = R(omega) (x - c) + c + v; the step is first limited to 0.5 rad and `maxMove`.
RigidTransform applyStep(const RigidTransform& G, Step& s, double maxMove) {
  double f = 1;
  const double a = s.omega.norm(), m = s.v.norm();
  if (a > 0.5) f = std::min(f, 0.5 / a);
  if (m > maxMove) f = std::min(f, maxMove / m);
  s.omega *= f;
  s.v *= f;
  const Eigen::Matrix3d R = expTwist(Twist{s.omega, Eigen::Vector3d::Zero()}).rotation;
  const RigidTransform S{R, s.centre + s.v - R * s.centre};
  return S * G;
}

bool small(const Step& s, double rotTol, double transTol) {
  return s.omega.norm() < rotTol && s.v.norm() < transTol;
}

// ---------------------------------------------------------------------------------------------
// Coarse evaluation: tangent plane of the nearest tessellation vertex.
void evaluateCoarse(const Reference& ref, const Eigen::MatrixX3d& P, const RigidTransform& G, int threads,
                    Evaluation& e) {
  const int n = static_cast<int>(P.rows());
  e.q.resize(n, 3);
  e.r.resize(n);
  e.grad.resize(n, 3);
  if (static_cast<int>(e.vertex.size()) != n) e.vertex.assign(n, -1);
  forBlocks(n, threads, [&](int begin, int end, int) {
    for (int i = begin; i < end; ++i) {
      const Eigen::Vector3d q = G.rotation * P.row(i).transpose() + G.translation;
      const int k = ref.tree.nearest(q, e.vertex[i], nullptr);
      const Eigen::Vector3d nk = ref.normals.row(k).transpose();
      e.q.row(i) = q.transpose();
      e.r[i] = nk.dot(q - ref.vertices.row(k).transpose());
      e.grad.row(i) = nk.transpose();
      e.vertex[i] = k;
    }
  });
}

// Coarse ICP iterations; returns the iterations done.
int coarseIcp(const Reference& ref, const Eigen::MatrixX3d& P, RigidTransform& G, int maxIterations,
              double rotTol, double transTol, const RegistrationOptions& o, Evaluation& e,
              std::vector<double>& scratch) {
  Eigen::VectorXd w;
  int it = 0;
  for (; it < maxIterations; ++it) {
    evaluateCoarse(ref, P, G, o.threads, e);
    const RobustStats s = robustStats(e.r, o, scratch);
    robustWeights(e.r, o, s, w);
    Step step = solveStep(e, w, ref.radius, o.threads);
    if (step.usedPoints < 6) break;
    G = applyStep(G, step, ref.radius);
    if (small(step, rotTol, transTol)) {
      ++it;
      break;
    }
  }
  return it;
}

// Smooth evaluation from seeds (warm start), optional global check of suspicious or all points.
// Returns the number of global queries made and whether any foot changed by the check.
struct CheckResult {
  int queries = 0;
  bool changed = false;
};

void residualsFromClosestPoints(Evaluation& e, int begin, int end) {
  for (int i = begin; i < end; ++i) {
    const ClosestPoint& cp = e.cps[i];
    if (cp.onBoundary && cp.distance > 0) {
      // Foot on the open boundary: the distance's gradient is the unit vector from the foot.
      e.r[i] = cp.distance;
      e.grad.row(i) = (e.q.row(i) - cp.position.transpose()) / cp.distance;
    } else {
      e.r[i] = cp.signedDistance;
      e.grad.row(i) = cp.normal.transpose();
    }
  }
}

void evaluateSmooth(const Reference& ref, const Eigen::MatrixX3d& P, const RigidTransform& G, int threads,
                    Evaluation& e) {
  const int n = static_cast<int>(P.rows());
  e.q = G.applyToRows(P);
  e.r.resize(n);
  e.grad.resize(n, 3);
  e.cps = ref.query.closestPointsFrom(e.q, e.feet, threads, &e.feet);
  residualsFromClosestPoints(e, 0, n);
}

CheckResult globalCheck(const Reference& ref, GlobalCheck mode, int threads, Evaluation& e) {
  const int n = static_cast<int>(e.q.rows());
  CheckResult out;
  std::vector<int> check;
  if (mode == GlobalCheck::All) {
    check.resize(n);
    std::iota(check.begin(), check.end(), 0);
  } else {
    std::vector<char> flag(n, 0);
    forBlocks(n, threads, [&](int begin, int end, int) {
      for (int i = begin; i < end; ++i) {
        double d2 = 0;
        const int hint = static_cast<int>(e.vertex.size()) == n ? e.vertex[i] : -1;
        ref.tree.nearest(e.q.row(i).transpose(), hint, &d2);
        const ClosestPoint& cp = e.cps[i];
        flag[i] = cp.status != Status::Success || cp.distance > std::sqrt(d2) * (1 + 1e-12) + 1e-12 * ref.radius;
      }
    });
    for (int i = 0; i < n; ++i)
      if (flag[i]) check.push_back(i);
  }
  if (check.empty()) return out;
  Eigen::MatrixX3d X(static_cast<Eigen::Index>(check.size()), 3);
  for (std::size_t k = 0; k < check.size(); ++k) X.row(static_cast<Eigen::Index>(k)) = e.q.row(check[k]);
  std::vector<FootModel> models;
  const std::vector<ClosestPoint> g = ref.query.closestPoints(X, threads, &models);
  out.queries = static_cast<int>(check.size());
  for (std::size_t k = 0; k < check.size(); ++k) {
    const int i = check[k];
    if (g[k].distance < e.cps[i].distance - 1e-12 * ref.radius) out.changed = true;
    if (g[k].distance <= e.cps[i].distance) {
      e.cps[i] = g[k];
      e.feet[i] = models[k];
      residualsFromClosestPoints(e, i, i + 1);
    }
  }
  return out;
}

std::string fmt3(const Eigen::RowVector3d& x) { return detail::concat(x[0], ", ", x[1], ", ", x[2]); }

void validate(const Eigen::MatrixX3d& points, const RegistrationOptions& o) {
  if (points.rows() < 6)
    CARPUS_THROW_INPUT("registration: needs at least 6 points (6 degrees of freedom), got ", points.rows());
  for (Eigen::Index i = 0; i < points.rows(); ++i) {
    if (!points.row(i).allFinite())
      CARPUS_THROW_INPUT("registration: point row ", i, " (0-based) is (", fmt3(points.row(i)),
                         "): expected finite coordinates");
    if (beyondQueryRange(points.row(i)))
      CARPUS_THROW_INPUT("registration: point row ", i, " (0-based) is (", fmt3(points.row(i)),
                         "): a coordinate beyond 1e150 mm, where squared distances overflow");
  }
  if (!(o.trimFraction > 0 && o.trimFraction <= 1))
    CARPUS_THROW_INPUT("registration: trimFraction must be in (0, 1], got ", o.trimFraction);
  if (o.rollStarts < 1) CARPUS_THROW_INPUT("registration: rollStarts must be >= 1, got ", o.rollStarts);
  if (o.startSamples < 6) CARPUS_THROW_INPUT("registration: startSamples must be >= 6, got ", o.startSamples);
  if (o.coarseSamples < 6) CARPUS_THROW_INPUT("registration: coarseSamples must be >= 6, got ", o.coarseSamples);
  if (o.startIterations < 0 || o.maxCoarseIterations < 0)
    CARPUS_THROW_INPUT("registration: startIterations and maxCoarseIterations must be >= 0");
  if (o.maxIterations < 1) CARPUS_THROW_INPUT("registration: maxIterations must be >= 1, got ", o.maxIterations);
  if (!(o.lossTuning >= 0) || !std::isfinite(o.lossTuning))
    CARPUS_THROW_INPUT("registration: lossTuning must be >= 0 (0 = default), got ", o.lossTuning);
  if (!(o.minSigmaMm > 0) || !std::isfinite(o.minSigmaMm))
    CARPUS_THROW_INPUT("registration: minSigmaMm must be > 0, got ", o.minSigmaMm);
  if (!(o.inlierCutoff > 0)) CARPUS_THROW_INPUT("registration: inlierCutoff must be > 0, got ", o.inlierCutoff);
  if (!(o.rotationTolerance > 0) || !(o.translationTolerance > 0))
    CARPUS_THROW_INPUT("registration: rotationTolerance and translationTolerance must be > 0");
  if (!(o.refineRatio >= 1)) CARPUS_THROW_INPUT("registration: refineRatio must be >= 1, got ", o.refineRatio);
  if (o.globalCheckInterval < 1)
    CARPUS_THROW_INPUT("registration: globalCheckInterval must be >= 1, got ", o.globalCheckInterval);
  if (!(o.maxScaleRatio > 0)) CARPUS_THROW_INPUT("registration: maxScaleRatio must be > 0, got ", o.maxScaleRatio);
  if (o.initialTransform)
    validateRigid(o.initialTransform->rotation, o.initialTransform->translation, "registration: initialTransform");
}

// Evenly strided subsample of at most m rows (the points themselves when m >= n).
Eigen::MatrixX3d stridedSubsample(const Eigen::MatrixX3d& P, int m) {
  const Eigen::Index n = P.rows();
  if (m >= n) return P;
  Eigen::MatrixX3d sub(m, 3);
  for (int k = 0; k < m; ++k) sub.row(k) = P.row(static_cast<Eigen::Index>((static_cast<long long>(k) * n) / m));
  return sub;
}

double rotationDifference(const RigidTransform& a, const RigidTransform& b) {
  return (RigidTransform{a.rotation * b.rotation.transpose(), Eigen::Vector3d::Zero()}).rotationAngle();
}


// Fills everything in `res` but the start fields; `res.coarseIterations` is added to.
void refine(const Reference& ref, const Eigen::MatrixX3d& points, RigidTransform G, const RegistrationOptions& o,
            RegistrationResult& res) {
  const int n = static_cast<int>(points.rows());
  std::vector<double> scratch;
  Evaluation e;
  const double coarseRot = 1e-4, coarseTrans = 1e-3 * ref.radius;

  // --- 2. coarse ICP against the tessellation vertices' tangent planes (on a subsample: its accuracy
  // is bounded by the vertex spacing anyway), then the nearest vertices of all points as seeds.
  res.coarseIterations += coarseIcp(ref, stridedSubsample(points, o.coarseSamples), G, o.maxCoarseIterations,
                                    coarseRot, coarseTrans, o, e, scratch);
  evaluateCoarse(ref, points, G, o.threads, e);
  e.feet.resize(n);
  for (int i = 0; i < n; ++i) e.feet[i] = FootModel{ref.sites[e.vertex[i]]};

  // --- 3./4. smooth surface: robust stage, then least squares on the frozen inliers.
  enum class Stage { Robust, LeastSquares } stage = Stage::Robust;
  Eigen::VectorXd w(n);
  RobustStats stats;
  std::vector<char> inlier(n, 1);
  bool converged = false, degenerate = false;
  int it = 0;
  int lastCheck = -1;
  auto freeze = [&]() {
    for (int i = 0; i < n; ++i) {
      const double a = std::abs(e.r[i]);
      inlier[i] = a <= stats.trim && a <= o.inlierCutoff * stats.sigma;
    }
  };
  for (it = 1; it <= o.maxIterations; ++it) {
    evaluateSmooth(ref, points, G, o.threads, e);
    if (it == 1 || (it - 1) % o.globalCheckInterval == 0) {
      res.globalQueries += globalCheck(ref, o.globalCheck, o.threads, e).queries;
      lastCheck = it;
    }
    auto computeStep = [&]() {
      if (stage == Stage::Robust) {
        stats = robustStats(e.r, o, scratch);
        robustWeights(e.r, o, stats, w);
        Step s = solveStep(e, w, ref.radius, o.threads);
        // Freeze once the step moves the points by less than half the robust sigma (the inlier
        // classification no longer changes materially), or after half the iterations.
        const double motion = s.omega.norm() * ref.radius + s.v.norm();
        if (motion > 0.5 * stats.sigma && it <= o.maxIterations / 2) return s;
        stage = Stage::LeastSquares;
        freeze();
      }
      for (int i = 0; i < n; ++i) w[i] = inlier[i] ? 1.0 : 0.0;
      return solveStep(e, w, ref.radius, o.threads);
    };
    Step step = computeStep();
    if (step.usedPoints < 6) {
      res.status = Status::NumericalIssue;
      res.message = detail::concat("registration: only ", step.usedPoints,
                                   " points kept by the robust weights (need >= 6)");
      break;
    }
    if (stage == Stage::LeastSquares && small(step, o.rotationTolerance, o.translationTolerance)) {
      if (lastCheck != it) {  // final global check before accepting
        const CheckResult c = globalCheck(ref, o.globalCheck, o.threads, e);
        res.globalQueries += c.queries;
        lastCheck = it;
        if (c.changed) step = computeStep();
      }
      if (small(step, o.rotationTolerance, o.translationTolerance)) {
        degenerate = step.degenerate;
        G = applyStep(G, step, ref.radius);
        converged = true;
        break;
      }
    }
    degenerate = step.degenerate;
    G = applyStep(G, step, ref.radius);
  }
  res.iterations = std::min(it, o.maxIterations);

  // --- statistics from the last evaluation.
  res.transform = G.inverse();
  res.residuals = e.r;
  if (stage == Stage::Robust) freeze();  // stopped before freezing
  res.inliers = inlier;
  res.sigmaMm = robustStats(e.r, o, scratch).sigma;
  int count = 0;
  double sum2 = 0, sum = 0, mx = 0;
  for (int i = 0; i < n; ++i)
    if (inlier[i]) {
      const double a = std::abs(e.r[i]);
      ++count;
      sum += a;
      sum2 += a * a;
      mx = std::max(mx, a);
    }
  if (count > 0) {
    res.rmsMm = std::sqrt(sum2 / count);
    res.meanMm = sum / count;
    res.maxMm = mx;
  }
  res.inlierFraction = static_cast<double>(count) / n;
  // Precision from the information of the inlier residuals (independent noise of the residuals' RMS):
  // J_i = [(q_i - c) x g_i, g_i] in the reference frame; covariance rms^2 (J^T J)^-1.
  if (count >= 6 && res.rmsMm > 0) {
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (int i = 0; i < n; ++i)
      if (inlier[i]) c += e.q.row(i).transpose();
    c /= count;
    Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
    for (int i = 0; i < n; ++i) {
      if (!inlier[i]) continue;
      const Eigen::Vector3d g = e.grad.row(i).transpose();
      Eigen::Matrix<double, 6, 1> j;
      j << (e.q.row(i).transpose() - c).cross(g), g;
      H.selfadjointView<Eigen::Lower>().rankUpdate(j);
    }
    H = H.selfadjointView<Eigen::Lower>();
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> full(H);
    if (full.eigenvalues()(0) > 1e-12 * full.eigenvalues()(5)) {
      const Eigen::Matrix<double, 6, 6> C = res.rmsMm * res.rmsMm * H.inverse();
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> rot(C.topLeftCorner<3, 3>()),
          tra(C.bottomRightCorner<3, 3>());
      res.rotationSigmaDeg = std::sqrt(std::max(0.0, rot.eigenvalues()(2))) * 180.0 / 3.14159265358979323846;
      res.translationSigmaMm = std::sqrt(std::max(0.0, tra.eigenvalues()(2)));
      res.weakestRotationAxis = (res.transform.rotation * rot.eigenvectors().col(2)).normalized();
    } else {
      res.rotationSigmaDeg = res.translationSigmaMm = std::numeric_limits<double>::infinity();
    }
  }
  if (res.status == Status::Success) {
    if (degenerate) {
      res.status = Status::NumericalIssue;
      res.message =
          "registration: the points do not constrain all six degrees of freedom (symmetric surface or "
          "patch: sphere, plane, cylinder); the unconstrained directions were left unchanged";
    } else if (!converged) {
      res.status = Status::NoConvergence;
      res.message = detail::concat("registration: no convergence after ", o.maxIterations, " iterations");
    }
  }
}

}  // namespace

struct RegistrationReference::Impl {
  Reference ref;
  explicit Impl(const SurfaceQuery& q) : ref(q) {
    surfaceMoments(q.tessellation().mesh, ref.centroid, ref.covariance);
    ref.radius = std::max(robustRadius(ref.vertices), 1e-9);
  }
};

RegistrationReference::RegistrationReference(const SurfaceQuery& query) : impl_(std::make_unique<Impl>(query)) {}
RegistrationReference::~RegistrationReference() = default;
RegistrationReference::RegistrationReference(RegistrationReference&&) noexcept = default;
RegistrationReference& RegistrationReference::operator=(RegistrationReference&&) noexcept = default;
const SurfaceQuery& RegistrationReference::query() const { return impl_->ref.query; }
double RegistrationReference::robustRadiusMm() const { return impl_->ref.radius; }

RegistrationResult registerSurface(const SurfaceQuery& reference, const Eigen::MatrixX3d& points,
                                   const RegistrationOptions& options) {
  validate(points, options);
  return registerSurface(RegistrationReference(reference), points, options);
}

RegistrationResult registerSurface(const RegistrationReference& reference, const Eigen::MatrixX3d& points,
                                   const RegistrationOptions& options) {
  validate(points, options);
  const RegistrationOptions& o = options;
  const int n = static_cast<int>(points.rows());
  const Reference& ref = reference.impl_->ref;
  const double pointRadius = robustRadius(points);
  if (pointRadius > o.maxScaleRatio * ref.radius)
    CARPUS_THROW_INPUT("registration: the points are far larger than the reference surface (robust radius ",
                       pointRadius, " mm vs ", ref.radius, " mm, ratio ", pointRadius / ref.radius,
                       " > maxScaleRatio ", o.maxScaleRatio, "): wrong units or the wrong surface?");

  if (o.initialTransform) {
    RegistrationResult res;
    res.startsTried = 1;
    refine(ref, points, o.initialTransform->inverse(), o, res);
    return res;
  }

  // --- 1. principal-axes starts, scored on a subsample after a few coarse iterations.
  // G maps the points onto the reference.
  std::vector<double> scratch;
  Evaluation e;
  const double coarseRot = 1e-4, coarseTrans = 1e-3 * ref.radius;
  const Eigen::Vector3d mu = points.colwise().mean().transpose();
  const Eigen::MatrixX3d centred = points.rowwise() - mu.transpose();
  const Eigen::Matrix3d cov = centred.transpose() * centred / static_cast<double>(n);
  const Eigen::Matrix3d Ep = principalAxes(cov), Es = principalAxes(ref.covariance);
  const Eigen::MatrixX3d sub = stridedSubsample(points, o.startSamples);
  struct Start {
    RigidTransform G;
    double score = kInf;  // trimmed RMS on the subsample, then after refinement on all points
    int iterations = 0;
    bool refined = false;
    RegistrationResult result;
  };
  std::vector<Start> starts;
  for (int s1 = 1; s1 >= -1; s1 -= 2)
    for (int k = 0; k < o.rollStarts; ++k) {
      const double phi = 2 * kPi * k / o.rollStarts;
      Eigen::Matrix3d roll;
      roll << 1, 0, 0, 0, std::cos(phi), -std::sin(phi), 0, std::sin(phi), std::cos(phi);
      const Eigen::Matrix3d F = Eigen::Vector3d(s1, 1, s1).asDiagonal();
      const Eigen::Matrix3d R0 = Es * roll * F * Ep.transpose();
      Start st;
      st.G = RigidTransform{R0, ref.centroid - R0 * mu};
      st.iterations = coarseIcp(ref, sub, st.G, o.startIterations, coarseRot, coarseTrans, o, e, scratch);
      evaluateCoarse(ref, sub, st.G, o.threads, e);
      st.score = trimmedRms(e.r, o.trimFraction, scratch);
      starts.push_back(st);
    }
  auto distinct = [&](const RigidTransform& a, const RigidTransform& b) {
    return rotationDifference(a, b) > degToRad(2.0) || (a.apply(mu) - b.apply(mu)).norm() > 0.1 * ref.radius;
  };
  // Distinct solutions: greedy clustering in order of score; representatives in `reps`.
  auto cluster = [&]() {
    std::vector<int> order(starts.size());
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return starts[a].score < starts[b].score; });
    std::vector<int> reps;
    for (int i : order) {
      bool isNew = true;
      for (int r : reps)
        if (!distinct(starts[i].G, starts[r].G)) {
          isNew = false;
          break;
        }
      if (isNew) reps.push_back(i);
    }
    return reps;
  };
  std::vector<int> reps = cluster();
  // --- 2.-4. refine the best start, and every distinct solution whose start score is within
  // refineRatio of the best (a near-tie at the start stage, where the coarse scores are not decisive).
  const double bestStartScore = starts[reps[0]].score;
  for (int r : reps)
    if (r == reps[0] || starts[r].score <= o.refineRatio * bestStartScore) {
      Start& st = starts[r];
      st.result.coarseIterations = st.iterations;
      refine(ref, points, st.G, o, st.result);
      st.refined = true;
      st.G = st.result.transform.inverse();
      st.score = trimmedRms(st.result.residuals, o.trimFraction, scratch);
    }
  int refinedCount = 0;
  for (const Start& st : starts) refinedCount += st.refined;
  if (refinedCount > 1) reps = cluster();  // refined scores replace the start scores
  // The best refined solution (refined scores are never above their start scores in practice, but
  // pick among refined ones explicitly).
  // Over all starts: after re-clustering, a refined start may share a cluster with an unrefined one
  // whose (coarse) score is lower, so it need not be a representative.
  int bestIdx = -1;
  for (int r = 0; r < static_cast<int>(starts.size()); ++r)
    if (starts[r].refined && (bestIdx < 0 || starts[r].score < starts[bestIdx].score)) bestIdx = r;
  CARPUS_ASSERT(bestIdx >= 0, "registration: no start was refined");
  RegistrationResult res = starts[bestIdx].result;
  res.startsTried = static_cast<int>(starts.size());
  res.refinedStarts = refinedCount;
  res.distinctSolutions = static_cast<int>(reps.size());
  res.bestStartRmsMm = starts[bestIdx].score;
  double second = kInf;
  for (int r : reps)
    if (r != bestIdx) second = std::min(second, starts[r].score);
  if (second < kInf) {
    res.secondStartRmsMm = second;
    res.ambiguityGapMm = second - res.bestStartRmsMm;
    res.ambiguity = second > 0 ? std::min(1.0, res.bestStartRmsMm / second) : 1.0;
  }
  return res;
}

}  // namespace carpus::kinematics
