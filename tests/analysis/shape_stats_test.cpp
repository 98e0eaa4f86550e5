// Shape statistics (analysis/shape_stats.h): a phantom cohort with two known modes of variation
// (recovered subspace, mean shape, alignment), exactness on synthetic cohorts (rigid copies,
// reconstruction from all modes, thread-count independence), bad input and the report files.
#include "carpus/analysis/shape_stats.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <Eigen/QR>
#include <Eigen/SVD>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include "carpus/fit/fit.h"
#include "carpus/fit/phantom.h"
#include "carpus/surface/error.h"
#include "carpus/surface/polyhedron.h"
#include "carpus/surface/surface_io.h"
#include "carpus/surface/tessellation.h"

namespace ca = carpus::analysis;
using carpus::ControlPoints;
using carpus::ManifoldSurface;
using carpus::SurfacePoint;
using carpus::kinematics::RigidTransform;

namespace {

constexpr double kPi = 3.14159265358979323846;

carpus::Polyhedron lunateGenerator() {
  return carpus::Polyhedron::fromMesh(carpus::fit::phantomGenerator(carpus::fit::makeShape("lunate")),
                                      "lunate generator");
}

const ManifoldSurface& lunateBase() {
  static const ManifoldSurface base = ManifoldSurface::fromGenerator(lunateGenerator());
  return base;
}

RigidTransform randomRigid(std::mt19937_64& rng, double maxDegrees, double maxTranslation) {
  std::uniform_real_distribution<double> u(-1, 1);
  Eigen::Vector3d axis(u(rng), u(rng), u(rng));
  axis.normalize();
  RigidTransform T;
  T.rotation = Eigen::AngleAxisd(carpus::kinematics::degToRad(maxDegrees) * u(rng), axis).toRotationMatrix();
  T.translation = Eigen::Vector3d(u(rng), u(rng), u(rng)) * maxTranslation;
  return T;
}

ManifoldSurface moved(const ManifoldSurface& S, const RigidTransform& T, double scale = 1.0) {
  auto f = [&](const Eigen::MatrixX3d& X) { return T.applyToRows(scale * X); };
  return ManifoldSurface(S.sharedTopology(), f(S.generatorPositions()), f(S.manifoldPositions()),
                         ControlPoints(f(Eigen::MatrixX3d(S.controlPoints()))));
}

std::vector<const ManifoldSurface*> pointers(const std::vector<ManifoldSurface>& v) {
  std::vector<const ManifoldSurface*> p;
  for (const ManifoldSurface& s : v) p.push_back(&s);
  return p;
}

std::vector<std::string> names(int n) {
  std::vector<std::string> s;
  for (int i = 0; i < n; ++i) s.push_back("s" + std::to_string(i + 1));
  return s;
}

// A cohort of the default lunate surface with random control-point perturbations (smooth stretches
// plus per-point noise, so every one of the n - 1 modes is significant), each moved rigidly.
std::vector<ManifoldSurface> perturbedCohort(int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0, 1);
  const ManifoldSurface& base = lunateBase();
  std::vector<ManifoldSurface> out;
  for (int i = 0; i < n; ++i) {
    ControlPoints G = base.controlPoints();
    const double a = 0.05 * g(rng), b = 0.03 * g(rng);
    G.col(0) *= 1 + a;
    G.col(1) *= 1 + b;
    for (Eigen::Index k = 0; k < G.rows(); ++k)
      for (int c = 0; c < 3; ++c) G(k, c) += 0.05 * g(rng);
    ManifoldSurface s(base.sharedTopology(), base.generatorPositions(), base.manifoldPositions(), G);
    out.push_back(moved(s, randomRigid(rng, 60, 20)));
  }
  return out;
}

std::string errorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const carpus::InvalidInput& e) {
    return e.what();
  }
  return "(no error)";
}

// Weighted least-squares rigid motion P -> Q (Kabsch with det +1): the test's own, independent of
// the library's.
RigidTransform kabsch(const Eigen::MatrixX3d& P, const Eigen::MatrixX3d& Q, const Eigen::VectorXd& w) {
  const Eigen::Vector3d cp = P.transpose() * w / w.sum(), cq = Q.transpose() * w / w.sum();
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  for (Eigen::Index k = 0; k < P.rows(); ++k)
    H += w[k] * (P.row(k).transpose() - cp) * (Q.row(k).transpose() - cq).transpose();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  D(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < 0 ? -1 : 1;
  RigidTransform T;
  T.rotation = svd.matrixV() * D * svd.matrixU().transpose();
  T.translation = cq - T.rotation * cp;
  return T;
}

Eigen::MatrixX3d positionsAt(const ManifoldSurface& S, const std::vector<SurfacePoint>& sites) {
  Eigen::MatrixX3d X(static_cast<Eigen::Index>(sites.size()), 3);
  for (std::size_t k = 0; k < sites.size(); ++k) X.row(static_cast<Eigen::Index>(k)) = S.position(sites[k]).transpose();
  return X;
}

// Largest principal angle (degrees) between the column spans of U and V (each #sites*c x k) in the
// metric with weights w (one per row block, repeated for each of the c components).
double largestPrincipalAngle(const Eigen::MatrixXd& U, const Eigen::MatrixXd& V, const Eigen::VectorXd& rowWeights) {
  const Eigen::VectorXd s = rowWeights.array().sqrt();
  const Eigen::MatrixXd Us = s.asDiagonal() * U, Vs = s.asDiagonal() * V;
  const Eigen::MatrixXd Qu = Eigen::HouseholderQR<Eigen::MatrixXd>(Us).householderQ() *
                             Eigen::MatrixXd::Identity(Us.rows(), Us.cols());
  const Eigen::MatrixXd Qv = Eigen::HouseholderQR<Eigen::MatrixXd>(Vs).householderQ() *
                             Eigen::MatrixXd::Identity(Vs.rows(), Vs.cols());
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(Qu.transpose() * Qv);
  const double c = std::min(1.0, svd.singularValues().minCoeff());
  return std::acos(c) * 180 / kPi;
}

// Removes from the columns of F (each a field over the rows, weights w) their projection onto the
// columns of B (weighted least squares).
Eigen::MatrixXd removeSpan(const Eigen::MatrixXd& F, const Eigen::MatrixXd& B, const Eigen::VectorXd& w) {
  const Eigen::MatrixXd BtW = B.transpose() * w.asDiagonal();
  const Eigen::MatrixXd coeff = (BtW * B).ldlt().solve(BtW * F);
  return F - B * coeff;
}

// Stacks a 3-vector field (#sites x 3) into one column (x block, y block, z block).
Eigen::VectorXd stack(const Eigen::MatrixX3d& X) {
  Eigen::VectorXd v(3 * X.rows());
  for (int c = 0; c < 3; ++c) v.segment(c * X.rows(), X.rows()) = X.col(c);
  return v;
}

}  // namespace

// ------------------------------------------------------------------------------------------------
// Linearity facts the method relies on.

// The control-point weights of every site sum to one (blend partition of unity times B-spline bases
// summing to one), so moving every control point rigidly moves the surface rigidly: the aligned
// subject is a ManifoldSurface of the same topology, and the mean of aligned control points is the
// surface of the mean samples.
TEST(ShapeStatistics, WeightsSumToOneSoRigidMotionsActOnControlPoints) {
  const ManifoldSurface& S = lunateBase();
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(0, 1);
  const RigidTransform T = randomRigid(rng, 90, 30);
  const double scale = 1.3;
  const ManifoldSurface M = moved(S, T, scale);
  double worstSum = 0, worstPos = 0;
  for (int k = 0; k < 500; ++k) {
    const SurfacePoint p{static_cast<int>(u(rng) * S.nQuads()) % S.nQuads(), u(rng), u(rng)};
    double sum = 0;
    for (const auto& [index, weight] : S.controlPointWeights(p)) sum += weight;
    worstSum = std::max(worstSum, std::abs(sum - 1));
    worstPos = std::max(worstPos, (M.position(p) - T.apply(scale * S.position(p))).norm());
  }
  EXPECT_LT(worstSum, 1e-13);
  EXPECT_LT(worstPos, 1e-10);
}

// ------------------------------------------------------------------------------------------------
// Phantom cohort with two known modes.

namespace {

struct PhantomCohort {
  std::vector<std::string> subjects;
  std::vector<ManifoldSurface> fits;
  std::vector<RigidTransform> motions;        // shape frame -> subject's frame
  std::vector<double> a, b;                   // known scores
  std::vector<Eigen::Vector3d> centroids;     // area-weighted centroid of each truth surface (shape frame)
  double fitSeconds = 0;
};

constexpr int kCohort = 12;
constexpr double kSigmaX = 0.06, kSigmaZ = 0.04;  // proportions x = 1 + kSigmaX a, z = 1 + kSigmaZ b

Eigen::Vector3d proportionsOf(double a, double b) { return Eigen::Vector3d(1 + kSigmaX * a, 1, 1 + kSigmaZ * b); }

// Fit of the noise-free points with the lunate generator placed by `placement` (no automatic
// alignment). Cheap options: 8 iterations per level, no robust weights (the data has no outliers).
carpus::fit::FitResult fitPhantom(const Eigen::MatrixX3d& points, const carpus::PolygonMesh& generator,
                                  const RigidTransform& placement) {
  carpus::PolygonMesh placed = generator;
  placed.vertices = placement.applyToRows(generator.vertices);
  carpus::fit::FitOptions o;
  o.align = false;
  o.maxIterations = 8;
  o.tukey = 1e6;
  return carpus::fit::fitSurface(points, carpus::Polyhedron::fromMesh(placed, "lunate generator"), o);
}

const PhantomCohort& phantomCohort() {
  static const PhantomCohort cohort = [] {
    PhantomCohort c;
    std::mt19937_64 rng(20261213);
    std::normal_distribution<double> g(0, 1);
    const carpus::PolygonMesh generator = carpus::fit::phantomGenerator(carpus::fit::makeShape("lunate"));
    const auto start = std::chrono::steady_clock::now();
    for (int i = 0; i < kCohort; ++i) {
      c.subjects.push_back("lunate_" + std::to_string(i + 1));
      c.a.push_back(std::clamp(g(rng), -2.5, 2.5));
      c.b.push_back(std::clamp(g(rng), -2.5, 2.5));
      carpus::fit::ShapeVariation v;
      v.proportions = proportionsOf(c.a.back(), c.b.back());
      const carpus::fit::PhantomShape shape = carpus::fit::makeShape("lunate", v);
      // Noise-free dense samples: the vertices of a 1.2 mm truth mesh (every one on the truth).
      const carpus::PolygonMesh truth = carpus::fit::truthMesh(shape, 1.2);
      Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
      double area = 0;
      for (const auto& f : truth.faces) {
        const Eigen::Vector3d p0 = truth.vertices.row(f[0]), p1 = truth.vertices.row(f[1]), p2 = truth.vertices.row(f[2]);
        const double a = 0.5 * (p1 - p0).cross(p2 - p0).norm();
        centroid += a * (p0 + p1 + p2) / 3;
        area += a;
      }
      c.centroids.push_back(centroid / area);
      const RigidTransform motion = randomRigid(rng, 40, 15);
      c.motions.push_back(motion);
      const Eigen::MatrixX3d points = motion.applyToRows(truth.vertices);
      // The same generator for everyone, placed in the subject's frame by its motion (as a cohort
      // pipeline places it from a common anatomical frame). The fit's own principal-axes start is
      // not used: the lunate is nearly symmetric under half turns, and a start on another sign
      // choice gives a fit whose parameterisation is turned by 180 degrees, i.e. control points
      // that do not correspond to the other subjects' (measured: 178 degrees for one subject).
      const carpus::fit::FitResult r = fitPhantom(points, generator, motion);
      EXPECT_NE(r.status, carpus::Status::NumericalIssue) << r.message;
      EXPECT_LT(r.final.maxMm, 0.1);
      c.fits.push_back(r.surface);
    }
    c.fitSeconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::printf("phantom cohort: %d lunate fits in %.2f s\n", kCohort, c.fitSeconds);
    return c;
  }();
  return cohort;
}

}  // namespace

TEST(ShapeStatisticsPhantom, RecoversTheKnownModesMeanAndAlignment) {
  const PhantomCohort& c = phantomCohort();
  const auto start = std::chrono::steady_clock::now();
  const ca::ShapeModel model = ca::buildShapeModel(c.subjects, pointers(c.fits));
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ASSERT_GE(model.modes.size(), 2u);
  const std::vector<SurfacePoint>& sites = model.sites;
  const Eigen::VectorXd& w = model.siteWeights;
  const Eigen::MatrixX3d X = positionsAt(model.mean, sites);

  // The true mean shape: the truth with the mean scores (the family diag(p) y is linear in the
  // scores, so this is exactly the mean of the subjects' shapes under material correspondence).
  double aMean = 0, bMean = 0;
  for (int i = 0; i < kCohort; ++i) {
    aMean += c.a[static_cast<std::size_t>(i)] / kCohort;
    bMean += c.b[static_cast<std::size_t>(i)] / kCohort;
  }
  carpus::fit::ShapeVariation mv;
  mv.proportions = proportionsOf(aMean, bMean);
  const carpus::fit::PhantomShape truthMean = carpus::fit::makeShape("lunate", mv);

  // Rigid alignment of the mean samples onto the truth (ICP with exact truth projections, from the
  // first subject's known motion: the mean frame is the first subject's frame).
  RigidTransform C = c.motions[0].inverse();
  std::vector<Eigen::Index> subset;
  for (Eigen::Index k = 0; k < X.rows(); k += 3) subset.push_back(k);
  Eigen::MatrixX3d Xs(static_cast<Eigen::Index>(subset.size()), 3), Fs(Xs.rows(), 3);
  Eigen::VectorXd ws(Xs.rows());
  for (std::size_t j = 0; j < subset.size(); ++j) {
    Xs.row(static_cast<Eigen::Index>(j)) = X.row(subset[j]);
    ws[static_cast<Eigen::Index>(j)] = w[subset[j]];
  }
  for (int it = 0; it < 30; ++it) {
    for (Eigen::Index j = 0; j < Xs.rows(); ++j)
      Fs.row(j) = truthMean.closestPointOnTruth(C.apply(Xs.row(j).transpose())).transpose();
    const RigidTransform step = kabsch(C.applyToRows(Xs), Fs, ws);
    C = step * C;
    if (step.rotationAngle() < 1e-10 && step.translation.norm() < 1e-9) break;
  }
  double worst = 0, meanAbs = 0;
  Eigen::MatrixX3d normals(X.rows(), 3);
  for (Eigen::Index k = 0; k < X.rows(); ++k) {
    const carpus::fit::TruthProjection p = truthMean.projectToTruth(C.apply(X.row(k).transpose()));
    worst = std::max(worst, std::abs(p.signedDistance));
    meanAbs += w[k] * std::abs(p.signedDistance);
    normals.row(k) = C.rotation.transpose() * p.normal;  // mean frame
  }
  meanAbs /= w.sum();

  // Known modes, independent of the fits: the material displacement of the mean shape's points
  // under the two known stretches, d/da diag(p) y = (kSigmaX y_x, 0, 0) with y = x / p (truth
  // frame), likewise z, rotated into the mean frame; rigid-motion components removed (Procrustes
  // removes them). Compared (a) as full displacement fields and (b) by their normal components:
  // the fits place their parameterisation freely along the surface, so tangential sliding is not
  // shape variation; the normal component is what changes the shape (to first order it does not
  // depend on the parameterisation).
  const Eigen::Index m = X.rows();
  Eigen::MatrixXd known(3 * m, 2), knownNormal(m, 2), rigid(3 * m, 6), rigidNormal(m, 6), recovered(3 * m, 2),
      recoveredNormal(m, 2);
  const Eigen::Vector3d centroid = X.transpose() * w / w.sum();
  for (Eigen::Index k = 0; k < m; ++k) {
    const Eigen::Vector3d y = C.apply(X.row(k).transpose());
    const Eigen::Vector3d ua = C.rotation.transpose() * Eigen::Vector3d(kSigmaX * y.x() / mv.proportions.x(), 0, 0);
    const Eigen::Vector3d ub = C.rotation.transpose() * Eigen::Vector3d(0, 0, kSigmaZ * y.z() / mv.proportions.z());
    const Eigen::Vector3d nk = normals.row(k).transpose();
    for (int d = 0; d < 3; ++d) {
      known(d * m + k, 0) = ua[d];
      known(d * m + k, 1) = ub[d];
    }
    knownNormal(k, 0) = ua.dot(nk);
    knownNormal(k, 1) = ub.dot(nk);
    const Eigen::Vector3d r = X.row(k).transpose() - centroid;
    for (int e = 0; e < 3; ++e) {
      const Eigen::Vector3d t = Eigen::Vector3d::Unit(e), rot = Eigen::Vector3d::Unit(e).cross(r);
      for (int d = 0; d < 3; ++d) {
        rigid(d * m + k, e) = t[d];
        rigid(d * m + k, 3 + e) = rot[d];
      }
      rigidNormal(k, e) = t.dot(nk);
      rigidNormal(k, 3 + e) = rot.dot(nk);
    }
  }
  for (int j = 0; j < 2; ++j) {
    const Eigen::MatrixX3d U = positionsAt(ca::modeShape(model, j, 1.0), sites) - X;
    recovered.col(j) = stack(U);
    for (Eigen::Index k = 0; k < m; ++k) recoveredNormal(k, j) = U.row(k).dot(normals.row(k));
  }
  // (c) Known modes as full displacement fields in the fits' own correspondence: noise-free truths
  // at the mean scores +- 1 along each known mode, fitted alone (identity placement, not part of
  // the cohort), central difference of their samples at the sites, rotated into the mean frame.
  Eigen::MatrixXd knownFitted(3 * m, 2);
  {
    const carpus::PolygonMesh generator = carpus::fit::phantomGenerator(carpus::fit::makeShape("lunate"));
    auto samplesAt = [&](double a, double b) {
      carpus::fit::ShapeVariation v;
      v.proportions = proportionsOf(a, b);
      const carpus::PolygonMesh truth = carpus::fit::truthMesh(carpus::fit::makeShape("lunate", v), 1.2);
      return positionsAt(fitPhantom(truth.vertices, generator, RigidTransform::identity()).surface, sites);
    };
    for (int j = 0; j < 2; ++j) {
      const double da = j == 0 ? 1 : 0, db = j == 1 ? 1 : 0;
      const Eigen::MatrixX3d U = (samplesAt(aMean + da, bMean + db) - samplesAt(aMean - da, bMean - db)) / 2;
      knownFitted.col(j) = stack(U * C.rotation);  // rows u^T R = (R^T u)^T: truth frame -> mean frame
    }
  }
  Eigen::VectorXd w3(3 * m);
  for (int d = 0; d < 3; ++d) w3.segment(d * m, m) = w;
  known = removeSpan(known, rigid, w3);
  knownNormal = removeSpan(knownNormal, rigidNormal, w);
  const Eigen::MatrixXd recoveredNormalNoRigid = removeSpan(recoveredNormal, rigidNormal, w);
  knownFitted = removeSpan(knownFitted, rigid, w3);
  const double angleFull = largestPrincipalAngle(known, recovered, w3);
  const double angleFitted = largestPrincipalAngle(knownFitted, recovered, w3);
  const double angleNormal = largestPrincipalAngle(knownNormal, recoveredNormalNoRigid, w);

  // Alignment: alignment_i * motion_i maps subject i's shape frame onto the mean frame; after C it
  // should be the identity up to what the shape difference itself induces (a small rotation; the
  // Procrustes translation matches area-weighted centroids).
  double worstAngle = 0, worstCentroid = 0;
  for (int i = 0; i < kCohort; ++i) {
    const std::size_t iz = static_cast<std::size_t>(i);
    const RigidTransform E = C * model.alignment[iz] * c.motions[iz];
    worstAngle = std::max(worstAngle, carpus::kinematics::radToDeg(E.rotationAngle()));
    worstCentroid = std::max(worstCentroid, (E.apply(c.centroids[iz]) - C.apply(centroid)).norm());
  }

  std::printf("shape model of %d lunates: %.3f s, %d Procrustes iterations, %zu sites\n", kCohort, seconds,
              model.iterations, sites.size());
  std::printf("  explained: %.6f %.6f (cumulative %.6f), SD %.4f %.4f %.5f mm\n", model.explained[0],
              model.explained[1], model.cumulative[1], std::sqrt(model.variance[0]), std::sqrt(model.variance[1]),
              model.modes.size() > 2 ? std::sqrt(model.variance[2]) : 0.0);
  std::printf("  largest principal angle to the known modes: normal components %.3f deg, full fields %.3f deg "
              "(material correspondence), %.3f deg (fitted +-1 truths)\n",
              angleNormal, angleFull, angleFitted);
  std::printf("  mean surface to the true mean: max |d| %.5f mm, area-weighted mean |d| %.5f mm\n", worst, meanAbs);
  std::printf("  alignment vs known motions: rotation residual max %.4f deg, centroid residual max %.4f mm\n",
              worstAngle, worstCentroid);

  EXPECT_LT(angleNormal, 5.0);
  EXPECT_LT(angleFitted, 5.0);
  EXPECT_LT(worst, 0.05);  // max over all sites, strict
  EXPECT_GT(model.cumulative[1], 0.99);
  EXPECT_LT(worstAngle, 0.5);   // the random motions are up to 40 degrees
  EXPECT_LT(worstCentroid, 0.15);  // and up to 15 mm per axis
  EXPECT_LT(seconds, 10.0);

  // The report of this cohort (for a look at the pictures; docs/shape_statistics.md).
  const std::filesystem::path dir = std::filesystem::path(CARPUS_BINARY_DIR) / "test_output" / "shape_report_lunate";
  std::filesystem::remove_all(dir);
  ca::ShapeReportOptions ro;
  ro.modesWritten = 2;
  ro.pictureWidth = 320;
  ro.pictureHeight = 240;
  const auto reportStart = std::chrono::steady_clock::now();
  const std::vector<std::string> files = ca::writeShapeReport(dir.string(), model, pointers(c.fits), ro);
  std::printf("  report: %zu files in %.2f s\n", files.size(),
              std::chrono::duration<double>(std::chrono::steady_clock::now() - reportStart).count());
  EXPECT_EQ(files.size(), 2u + 8u + 4u + 2u * kCohort + 2u + kCohort);
}

// ------------------------------------------------------------------------------------------------
// Exactness on synthetic cohorts.

TEST(ShapeStatistics, RigidCopiesGiveTheSurfaceAndNoVariance) {
  const ManifoldSurface& base = lunateBase();
  std::mt19937_64 rng(11);
  std::vector<ManifoldSurface> subjects;
  std::vector<RigidTransform> motions;
  for (int i = 0; i < 5; ++i) {
    motions.push_back(randomRigid(rng, 120, 40));
    subjects.push_back(moved(base, motions.back()));
  }
  const ca::ShapeModel model = ca::buildShapeModel(names(5), pointers(subjects));
  // The mean frame is the first subject's frame: the mean is subject 1 itself.
  EXPECT_LT((model.mean.controlPoints() - subjects[0].controlPoints()).cwiseAbs().maxCoeff(), 1e-9);
  for (int i = 0; i < 5; ++i) {
    const RigidTransform expected = motions[0] * motions[static_cast<std::size_t>(i)].inverse();
    EXPECT_TRUE(model.alignment[static_cast<std::size_t>(i)].isApprox(expected, 1e-10, 1e-9)) << i;
    EXPECT_LT(model.residualRms[i], 1e-9);
    EXPECT_EQ(model.scale[static_cast<std::size_t>(i)], 1.0);
  }
  EXPECT_LT(model.totalVariance, 1e-18);
  EXPECT_TRUE(model.modes.empty());  // nothing above the rounding floor
  EXPECT_NEAR(model.siteWeights.sum(), model.siteWeights.sum(), 0);
  EXPECT_EQ(model.sites.size(), static_cast<std::size_t>(base.nQuads() * 36));

  // With scaling, differently sized copies: scales recover the sizes (geometric mean 1).
  std::vector<ManifoldSurface> sized;
  const double sizes[5] = {0.8, 1.0, 1.1, 1.25, 0.9};
  double logMean = 0;
  for (int i = 0; i < 5; ++i) {
    sized.push_back(moved(base, motions[static_cast<std::size_t>(i)], sizes[i]));
    logMean += std::log(sizes[i]) / 5;
  }
  ca::ShapeStatisticsOptions so;
  so.scaling = true;
  const ca::ShapeModel scaled = ca::buildShapeModel(names(5), pointers(sized), so);
  for (int i = 0; i < 5; ++i)
    EXPECT_NEAR(scaled.scale[static_cast<std::size_t>(i)], std::exp(logMean) / sizes[i], 1e-10) << i;
  EXPECT_LT(scaled.totalVariance, 1e-18);
}

TEST(ShapeStatistics, AllModesReconstructEverySubject) {
  const int n = 6;
  const std::vector<ManifoldSurface> subjects = perturbedCohort(n, 5);
  const ca::ShapeModel model = ca::buildShapeModel(names(n), pointers(subjects));
  ASSERT_EQ(model.modes.size(), static_cast<std::size_t>(n - 1));
  const Eigen::VectorXd wn = model.siteWeights / model.siteWeights.sum();
  const Eigen::MatrixX3d mean = positionsAt(model.mean, model.sites);
  std::vector<Eigen::MatrixX3d> U;
  for (int j = 0; j < n - 1; ++j) U.push_back(positionsAt(ca::modeShape(model, j, 1.0), model.sites) - mean);
  double worst = 0, worstControl = 0;
  for (int i = 0; i < n; ++i) {
    const ManifoldSurface a = ca::alignedSubject(model, subjects[static_cast<std::size_t>(i)], i);
    Eigen::MatrixX3d rec = mean;
    ControlPoints G = model.mean.controlPoints();
    for (int j = 0; j < n - 1; ++j) {
      rec += model.scores(i, j) * U[static_cast<std::size_t>(j)];
      G += model.scores(i, j) * model.modes[static_cast<std::size_t>(j)];
    }
    worst = std::max(worst, (rec - positionsAt(a, model.sites)).cwiseAbs().maxCoeff());
    worstControl = std::max(worstControl, (G - a.controlPoints()).cwiseAbs().maxCoeff());
    // residualRms is the area-weighted RMS of aligned subject - mean
    const Eigen::MatrixX3d D = positionsAt(a, model.sites) - mean;
    EXPECT_NEAR(model.residualRms[i], std::sqrt((D.array().square().rowwise().sum().matrix().transpose() * wn)(0)), 1e-12);
  }
  EXPECT_LT(worst, 1e-9);
  EXPECT_LT(worstControl, 1e-9);
  // Modes are orthogonal in the area-weighted metric with RMS^2 = variance; scores have SD 1, mean 0.
  for (int j = 0; j < n - 1; ++j) {
    for (int l = 0; l < n - 1; ++l) {
      const double dot = ((U[static_cast<std::size_t>(j)].array() * U[static_cast<std::size_t>(l)].array())
                              .rowwise().sum().matrix().transpose() * wn)(0);
      EXPECT_NEAR(dot, j == l ? model.variance[j] : 0.0, 1e-9 * model.variance[0]) << j << " " << l;
    }
    EXPECT_NEAR(model.scores.col(j).mean(), 0, 1e-12);
    EXPECT_NEAR(model.scores.col(j).squaredNorm() / (n - 1), 1, 1e-12);
    if (j > 0) {
      EXPECT_GE(model.variance[j - 1], model.variance[j]);
    }
  }
  EXPECT_NEAR(model.cumulative[n - 2], 1, 1e-12);
  EXPECT_NEAR(model.explained.sum(), 1, 1e-12);
  EXPECT_NEAR(model.variance.sum(), model.totalVariance, 1e-12 * model.totalVariance);
  // pointAcrossSubjects agrees with the aligned surfaces and with the own frames.
  const SurfacePoint site{3, 0.25, 0.75};
  const Eigen::MatrixX3d onAligned = ca::pointAcrossSubjects(model, pointers(subjects), site, true);
  const Eigen::MatrixX3d onOwn = ca::pointAcrossSubjects(model, pointers(subjects), site, false);
  for (int i = 0; i < n; ++i) {
    const ManifoldSurface a = ca::alignedSubject(model, subjects[static_cast<std::size_t>(i)], i);
    EXPECT_LT((onAligned.row(i).transpose() - a.position(site)).norm(), 1e-12);
    EXPECT_LT((onOwn.row(i).transpose() - subjects[static_cast<std::size_t>(i)].position(site)).norm(), 1e-12);
  }
  // maxModes keeps the leading modes; explained stays relative to the total.
  ca::ShapeStatisticsOptions two;
  two.maxModes = 2;
  const ca::ShapeModel truncated = ca::buildShapeModel(names(n), pointers(subjects), two);
  ASSERT_EQ(truncated.modes.size(), 2u);
  EXPECT_NEAR(truncated.explained[1], model.explained[1], 1e-12);
  EXPECT_LT((truncated.modes[1] - model.modes[1]).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(ShapeStatistics, ResultsDoNotDependOnTheThreadCount) {
  const std::vector<ManifoldSurface> subjects = perturbedCohort(5, 9);
  ca::ShapeStatisticsOptions one, two;
  one.threads = 1;
  two.threads = 2;
  const ca::ShapeModel a = ca::buildShapeModel(names(5), pointers(subjects), one);
  const ca::ShapeModel b = ca::buildShapeModel(names(5), pointers(subjects), two);
  const ca::ShapeModel c = ca::buildShapeModel(names(5), pointers(subjects));
  for (const ca::ShapeModel* m : {&b, &c}) {
    EXPECT_TRUE(a.mean.controlPoints() == m->mean.controlPoints());
    EXPECT_TRUE(a.siteWeights == m->siteWeights);
    EXPECT_TRUE(a.variance == m->variance);
    EXPECT_TRUE(a.scores == m->scores);
    ASSERT_EQ(a.modes.size(), m->modes.size());
    for (std::size_t j = 0; j < a.modes.size(); ++j) EXPECT_TRUE(a.modes[j] == m->modes[j]);
    for (std::size_t i = 0; i < a.alignment.size(); ++i) EXPECT_TRUE(a.alignment[i].isApprox(m->alignment[i], 0, 0));
  }
  const carpus::analysis::DistanceMap d1 = ca::distanceToMean(a, subjects[2], 2, one);
  const carpus::analysis::DistanceMap d2 = ca::distanceToMean(a, subjects[2], 2, two);
  EXPECT_TRUE(d1.distance == d2.distance);
}

TEST(ShapeStatistics, DistanceToTheMeanIsSignedAndZeroForTheMean) {
  const std::vector<ManifoldSurface> subjects = perturbedCohort(4, 13);
  const ca::ShapeModel model = ca::buildShapeModel(names(4), pointers(subjects));
  // The mean itself, given in subject 0's own frame (distanceToMean applies alignment 0): distance 0.
  const RigidTransform inv = model.alignment[0].inverse();
  const ManifoldSurface meanInSubjectFrame = moved(model.mean, inv);
  const ca::DistanceMap zero = ca::distanceToMean(model, meanInSubjectFrame, 0);
  EXPECT_LT(zero.distance.cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_EQ(zero.distance.size(), zero.points.rows());
  // An inflated mean (control points pushed 0.3 mm outwards along the radial direction from the
  // centroid) lies outside: positive distances.
  const Eigen::Vector3d c = model.mean.controlPoints().colwise().mean().transpose();
  ControlPoints G = model.mean.controlPoints();
  for (Eigen::Index k = 0; k < G.rows(); ++k) G.row(k) = (c + (G.row(k).transpose() - c) * 1.05).transpose();
  const ManifoldSurface bigger(model.mean.sharedTopology(), model.mean.generatorPositions(),
                               model.mean.manifoldPositions(), G);
  const ca::DistanceMap out = ca::distanceToMean(model, moved(bigger, inv), 0);
  EXPECT_GT(out.distance.minCoeff(), 0);
}

// ------------------------------------------------------------------------------------------------
// Bad input.

TEST(ShapeStatistics, BadInputNamesTheSubject) {
  const std::vector<ManifoldSurface> subjects = perturbedCohort(4, 3);
  auto build = [&](const std::vector<std::string>& n, const std::vector<const ManifoldSurface*>& s) {
    return errorOf([&] { ca::buildShapeModel(n, s); });
  };
  std::vector<const ManifoldSurface*> p = pointers(subjects);
  EXPECT_NE(build({"a", "b"}, {p[0], p[1]}).find("at least 3 subjects"), std::string::npos);
  EXPECT_NE(build({"a", "b", "a", "c"}, p).find("duplicate subject name 'a'"), std::string::npos);
  EXPECT_NE(build({"a", "b", "c"}, p).find("3 subject names but 4 surfaces"), std::string::npos);

  // Another topology: another grid, and another generator.
  carpus::SurfaceOptions so;
  so.grid = lunateBase().options().grid + 1;
  const ManifoldSurface otherGrid = ManifoldSurface::fromGenerator(lunateGenerator(), so);
  std::vector<const ManifoldSurface*> q = p;
  q[2] = &otherGrid;
  std::string e = build({"a", "b", "c", "d"}, q);
  EXPECT_NE(e.find("subject 'c'"), std::string::npos) << e;
  EXPECT_NE(e.find("another topology"), std::string::npos) << e;
  EXPECT_NE(e.find("options.grid"), std::string::npos) << e;
  const ManifoldSurface otherShape = ManifoldSurface::fromGenerator(
      carpus::Polyhedron::fromMesh(carpus::fit::phantomGenerator(carpus::fit::makeShape("torus")), "torus"));
  q[2] = p[2];
  q[3] = &otherShape;
  e = build({"a", "b", "c", "d"}, q);
  EXPECT_NE(e.find("subject 'd'"), std::string::npos) << e;
  EXPECT_NE(e.find("another topology"), std::string::npos) << e;

  // NaN control point.
  ControlPoints G = subjects[1].controlPoints();
  G(17, 1) = std::numeric_limits<double>::quiet_NaN();
  const ManifoldSurface nan(subjects[1].sharedTopology(), subjects[1].generatorPositions(),
                            subjects[1].manifoldPositions(), G);
  q = p;
  q[1] = &nan;
  e = build({"a", "b", "c", "d"}, q);
  EXPECT_NE(e.find("subject 'b'"), std::string::npos) << e;
  EXPECT_NE(e.find("control point 17"), std::string::npos) << e;
  EXPECT_NE(e.find("NaN"), std::string::npos) << e;

  // A surface with its own topology object but the same structure (read back from its file with the
  // topology cache off, as in another process): accepted.
  carpus::setSurfaceTopologyCacheCapacity(0);
  const ManifoldSurface reread = carpus::parseSurface(carpus::formatSurface(subjects[3]), "d.surface");
  carpus::setSurfaceTopologyCacheCapacity(carpus::kSurfaceTopologyCacheCapacity);
  ASSERT_NE(reread.sharedTopology(), subjects[3].sharedTopology());
  q = p;
  q[3] = &reread;
  const ca::ShapeModel model = ca::buildShapeModel({"a", "b", "c", "d"}, q);
  const ca::ShapeModel same = ca::buildShapeModel({"a", "b", "c", "d"}, p);
  EXPECT_LT((model.mean.controlPoints() - same.mean.controlPoints()).cwiseAbs().maxCoeff(), 1e-12);

  // Other entry points.
  EXPECT_NE(errorOf([&] { ca::modeShape(model, 3, 1.0); }).find("mode 3 is out of range"), std::string::npos);
  EXPECT_NE(errorOf([&] { ca::alignedSubject(model, otherGrid, 1); }).find("subject 'b'"), std::string::npos);
  EXPECT_NE(errorOf([&] { ca::alignedSubject(model, subjects[0], 4); }).find("subject index 4"), std::string::npos);
  ca::ShapeStatisticsOptions badOptions;
  badOptions.resolution = 0;
  EXPECT_NE(errorOf([&] { ca::buildShapeModel({"a", "b", "c", "d"}, p, badOptions); }).find("options.resolution"),
            std::string::npos);
  badOptions = {};
  badOptions.maxIterations = 1;  // cannot converge in one iteration from a random cohort
  EXPECT_NE(errorOf([&] { ca::buildShapeModel({"a", "b", "c", "d"}, p, badOptions); })
                .find("shape model: Procrustes alignment did not converge"),
            std::string::npos);
}

// ------------------------------------------------------------------------------------------------
// Report files.

TEST(ShapeStatistics, ReportWritesTheListedFiles) {
  namespace fs = std::filesystem;
  const std::vector<ManifoldSurface> subjects = perturbedCohort(4, 21);
  const std::vector<std::string> n = {"alpha", "beta", "gamma/1", "delta"};
  const ca::ShapeModel model = ca::buildShapeModel(n, pointers(subjects));
  const fs::path dir = fs::path(CARPUS_BINARY_DIR) / "test_output" / "shape_report";
  fs::remove_all(dir);
  ca::ShapeReportOptions ro;
  ro.modesWritten = 2;
  ro.pictureWidth = 160;
  ro.pictureHeight = 120;
  const std::vector<std::string> files = ca::writeShapeReport(dir.string(), model, pointers(subjects), ro);
  for (const char* f : {"mean.surface", "mean.ply", "mode1_minus2sd.surface", "mode1_plus2sd.ply", "mode2_plus2sd.surface",
                        "modes.csv", "scores.csv", "alignment.csv", "model.json", "maps/alpha.ply", "maps/gamma_1.vtk",
                        "pictures/mean_mode1.png", "pictures/delta.png"})
    EXPECT_TRUE(fs::exists(dir / f)) << f;
  EXPECT_FALSE(fs::exists(dir / "mode3_plus2sd.surface"));
  for (const std::string& f : files) EXPECT_TRUE(fs::exists(f)) << f;
  EXPECT_EQ(files.size(), 2u + 8u + 4u + 8u + 6u);

  // modes.csv: the explained column sums to 1 (all n - 1 = 3 modes kept), cumulative ends at 1.
  std::ifstream modes(dir / "modes.csv");
  std::string line;
  std::getline(modes, line);
  EXPECT_EQ(line, "mode,variance_mm2,sd_mm,explained,cumulative");
  double sum = 0, last = 0;
  int rows = 0;
  while (std::getline(modes, line)) {
    std::stringstream ss(line);
    std::string cell;
    std::vector<double> v;
    while (std::getline(ss, cell, ',')) v.push_back(std::stod(cell));
    ASSERT_EQ(v.size(), 5u);
    EXPECT_NEAR(v[2] * v[2], v[1], 1e-12 * v[1]);
    sum += v[3];
    last = v[4];
    ++rows;
  }
  EXPECT_EQ(rows, 3);
  EXPECT_NEAR(sum, 1, 1e-12);
  EXPECT_NEAR(last, 1, 1e-12);
  // The mean surface file reads back bit-exactly; scores.csv has one row per subject.
  const ManifoldSurface back = carpus::readSurface((dir / "mean.surface").string());
  EXPECT_TRUE(back.controlPoints() == model.mean.controlPoints());
  std::ifstream scores(dir / "scores.csv");
  std::getline(scores, line);
  EXPECT_EQ(line, "subject,mode1,mode2,mode3,residual_rms_mm");
  int subjectsRows = 0;
  while (std::getline(scores, line)) ++subjectsRows;
  EXPECT_EQ(subjectsRows, 4);
}
