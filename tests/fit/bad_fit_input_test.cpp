// The fit rows of the bad-input matrix (docs/reliability.md): empty, too few, NaN/inf, coincident
// and collinear points, bad options; data at scales 1e-3 mm and 1e4 mm fit (RMS small relative to
// the object) or fail cleanly; an iteration cap gives NoConvergence (never a diverged surface); and the
// result does not depend on the thread count.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <string>

#include "carpus/fit/fit.h"
#include "test_util.h"
#include "surface/test_shapes.h"

using namespace carpus;
using carpus::fit::FitOptions;
using carpus::fit::fitSurface;

using carpus::test::errorOf;

namespace {


/// n points on an ellipsoid with semi-axes (12, 9, 7) * scale mm, centred at (3, -2, 5) * scale.
Eigen::MatrixX3d ellipsoidPoints(int n, double scale, unsigned seed = 7) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0, 1);
  Eigen::MatrixX3d P(n, 3);
  for (int i = 0; i < n; ++i) {
    Eigen::Vector3d d(g(rng), g(rng), g(rng));
    d.normalize();
    P.row(i) << scale * (3 + 12 * d.x()), scale * (-2 + 9 * d.y()), scale * (5 + 7 * d.z());
  }
  return P;
}

const Polyhedron& cubeGenerator() {
  static const Polyhedron g = test::poly(test::cubeMesh());
  return g;
}

FitOptions quickOptions() {
  FitOptions o;
  o.levels = 2;
  o.maxIterations = 8;
  o.threads = 2;
  return o;
}

}  // namespace

TEST(BadFitInput, PointSetsThatCannotBeFitted) {
  const Polyhedron& g = cubeGenerator();
  auto error = [&](const Eigen::MatrixX3d& P) { return errorOf([&] { fitSurface(P, g); }); };
  EXPECT_EQ(error(Eigen::MatrixX3d(0, 3)), "fit: 0 data points; a fit needs at least 20");
  EXPECT_EQ(error(ellipsoidPoints(19, 1)), "fit: 19 data points; a fit needs at least 20");
  Eigen::MatrixX3d P = ellipsoidPoints(100, 1);
  P(42, 1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(error(P), "fit: data point 42 has a non-finite coordinate");
  P(42, 1) = -std::numeric_limits<double>::infinity();
  EXPECT_EQ(error(P), "fit: data point 42 has a non-finite coordinate");
  // Finite, but beyond the range where squared distances are finite: named, not fitted as an outlier.
  P(42, 1) = -2e155;
  EXPECT_EQ(error(P), "fit: data point 42 has a coordinate of magnitude 2e+155 mm, beyond 1e150 mm (its squared "
                      "distances would overflow)");
  EXPECT_EQ(error(Eigen::MatrixX3d::Constant(50, 3, 4.5)), "fit: all data points coincide");
}

TEST(BadFitInput, BadOptions) {
  const Eigen::MatrixX3d P = ellipsoidPoints(200, 1);
  auto error = [&](const FitOptions& o) { return errorOf([&] { fitSurface(P, cubeGenerator(), o); }); };
  FitOptions o;
  o.levels = 4;
  EXPECT_EQ(error(o), "fit: levels must be 1, 2 or 3, got 4");
  o = FitOptions{};
  o.maxIterations = 0;
  EXPECT_EQ(error(o), "fit: maxIterations must be >= 1");
  o = FitOptions{};
  o.tolerance = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(error(o), "fit: tolerance must be > 0");
  o = FitOptions{};
  o.damping = -1;
  EXPECT_EQ(error(o), "fit: beta, alphaC, smoothness and damping must be >= 0");
  o = FitOptions{};
  o.tangentWeight = 0;
  EXPECT_EQ(error(o), "fit: tangentWeight must be in (0, 1], got 0");
  o.tangentWeight = 1.5;
  EXPECT_EQ(error(o), "fit: tangentWeight must be in (0, 1], got 1.5");
  o = FitOptions{};
  o.samplesPerVertex = -1;
  EXPECT_EQ(error(o), "fit: samplesPerVertex must be >= 0, got -1");
  o = FitOptions{};
  o.coarseTolerance = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(error(o), "fit: coarseTolerance must be >= 0");
  o = FitOptions{};
  o.boundaryWeight = -0.5;
  EXPECT_EQ(error(o), "fit: boundaryWeight must be a finite weight >= 0, got -0.5");
  o = FitOptions{};
  o.dataBoundary = Eigen::MatrixX3d::Zero(3, 3);
  o.dataBoundary(2, 1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(error(o), "fit: data boundary point 2 has a non-finite coordinate");
  o = FitOptions{};
  o.coherenceCell = -0.5;
  EXPECT_EQ(error(o), "fit: coherenceCell must be a finite size >= 0 mm, got -0.5");
  o.coherenceCell = std::numeric_limits<double>::infinity();
  EXPECT_EQ(error(o), "fit: coherenceCell must be a finite size >= 0 mm, got inf");
  o = FitOptions{};
  o.alignTies = -1;
  EXPECT_EQ(error(o), "fit: alignTies must be a finite fraction >= 0, got -1");
  o = FitOptions{};
  o.coherenceMinPoints = 0;
  EXPECT_EQ(error(o), "fit: coherenceMinPoints must be >= 1, got 0");
  o = FitOptions{};
  o.grossOutlierFactor = -1;
  EXPECT_EQ(error(o), "fit: grossOutlierFactor must be a finite factor >= 0, got -1");
  o.grossOutlierFactor = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(error(o), "fit: grossOutlierFactor must be a finite factor >= 0, got nan");
}

TEST(BadFitInput, DegenerateButFinitePointSetsFitOrFailCleanly) {
  // Collinear and coplanar data: no InvalidInput is promised, but the result is finite with a status.
  Eigen::MatrixX3d line(60, 3), plane(200, 3);
  for (int i = 0; i < 60; ++i) line.row(i) << i * 0.5, 0, 0;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-10, 10);
  for (int i = 0; i < 200; ++i) plane.row(i) << u(rng), u(rng), 0;
  for (const Eigen::MatrixX3d* P : {&line, &plane}) {
    try {
      const fit::FitResult r = fitSurface(*P, cubeGenerator(), quickOptions());
      // Said in a warning: the surface folds flat onto such data.
      ASSERT_FALSE(r.warnings.empty());
      EXPECT_THAT(r.warnings[0], testing::HasSubstr(P == &line ? "the data are nearly collinear" : "the data are nearly flat"));
      if (r.status == Status::Success) {
        EXPECT_TRUE(r.surface.controlPoints().allFinite());
        EXPECT_TRUE(std::isfinite(r.final.rmsMm));
      } else {
        EXPECT_FALSE(r.message.empty());
      }
    } catch (const InvalidInput&) {
      // a clean rejection is fine too
    }
  }
}

TEST(BadFitInput, Scales1em3And1e4MmFitOrFailCleanly) {
  for (double scale : {1e-4, 1.0, 1e3}) {  // ellipsoids of about 2e-3 mm, 20 mm and 2e4 mm
    SCOPED_TRACE(scale);
    const Eigen::MatrixX3d P = ellipsoidPoints(400, scale);
    const fit::FitResult r = fitSurface(P, cubeGenerator(), quickOptions());
    EXPECT_TRUE(r.status == Status::Success || r.status == Status::NoConvergence) << r.message;
    ASSERT_TRUE(r.surface.controlPoints().allFinite());
    // RMS relative to the size of the object (24 * scale mm): a fit, not a diverged surface.
    const double relative = r.final.rmsMm / (24 * scale);
    EXPECT_LT(relative, 0.02) << "rms " << r.final.rmsMm << " mm";
    RecordProperty("relative_rms_scale_" + std::to_string(scale), std::to_string(relative));
  }
}

TEST(BadFitInput, IterationCapReportsNoConvergenceWithAFiniteSurface) {
  FitOptions o = quickOptions();
  o.maxIterations = 1;
  o.tolerance = 1e-300;
  const fit::FitResult r = fitSurface(ellipsoidPoints(300, 1), cubeGenerator(), o);
  EXPECT_EQ(r.status, Status::NoConvergence);
  EXPECT_THAT(r.message, testing::HasSubstr("reached 1 iterations before the RMS change fell below the tolerance"));
  EXPECT_TRUE(r.surface.controlPoints().allFinite());
  EXPECT_TRUE(std::isfinite(r.final.rmsMm));
  EXPECT_EQ(r.distances.size(), 300);
}

TEST(BadFitInput, ResultIsIdenticalForOneAndTwoThreadsAndRepeatedRuns) {
  const Eigen::MatrixX3d P = ellipsoidPoints(400, 1, 11);
  FitOptions o = quickOptions();
  o.threads = 1;
  const fit::FitResult a = fitSurface(P, cubeGenerator(), o);
  o.threads = 2;
  const fit::FitResult b = fitSurface(P, cubeGenerator(), o);
  const fit::FitResult c = fitSurface(P, cubeGenerator(), o);
  EXPECT_EQ((a.surface.controlPoints() - b.surface.controlPoints()).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ((b.surface.controlPoints() - c.surface.controlPoints()).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ(a.final.rmsMm, b.final.rmsMm);
  EXPECT_EQ(a.status, b.status);
}
