#include <gtest/gtest.h>

#include <limits>
#include <random>
#include <string>

#include "carpus/surface/error.h"
#include "carpus/surface/point_tree.h"

using namespace carpus;

namespace {

// Clustered points (a few dense blobs and a sparse background), as tessellation vertices are.
Eigen::MatrixX3d clusteredPoints(int n, std::mt19937& rng) {
  std::normal_distribution<double> g(0, 1);
  std::uniform_real_distribution<double> u(-20, 20);
  Eigen::MatrixX3d P(n, 3);
  for (int i = 0; i < n; ++i) {
    if (i % 4 == 0) {
      P.row(i) << u(rng), u(rng), u(rng);
    } else {
      const double c = 5.0 * (i % 3) - 5.0;
      P.row(i) << c + 0.3 * g(rng), 0.3 * g(rng), -c + 0.3 * g(rng);
    }
  }
  return P;
}

}  // namespace

TEST(PointTree, NearestEqualsBruteForceWithAndWithoutHints) {
  std::mt19937 rng(11);
  const Eigen::MatrixX3d P = clusteredPoints(3000, rng);
  const PointTree tree(P);
  EXPECT_EQ(tree.size(), 3000);
  std::uniform_real_distribution<double> u(-30, 30), pick(0, 2999.99);
  int mismatches = 0;
  for (int k = 0; k < 2000; ++k) {
    const Eigen::Vector3d q(u(rng), u(rng), u(rng));
    Eigen::Index brute = 0;
    const double best = (P.rowwise() - q.transpose()).rowwise().squaredNorm().minCoeff(&brute);
    double d2 = -1;
    const int i = tree.nearest(q, -1, &d2);
    EXPECT_DOUBLE_EQ(d2, best) << "query " << k;
    EXPECT_DOUBLE_EQ((P.row(i).transpose() - q).squaredNorm(), best) << "query " << k;
    // Any hint (here a random point, far or near) only changes the search's starting bound.
    double d2h = -1;
    const int ih = tree.nearest(q, static_cast<int>(pick(rng)), &d2h);
    EXPECT_DOUBLE_EQ(d2h, best) << "query " << k;
    mismatches += (P.row(ih).transpose() - q).squaredNorm() != best;
  }
  EXPECT_EQ(mismatches, 0);
}

// Samples of a surface (an ellipsoid of 10 x 6 x 4 mm, ~2,500 points, as the alignment's proxy) and
// queries up to 5 mm off it, where the ball of the best distance reaches across many split planes.
TEST(PointTree, NearestOnSurfaceSamplesEqualsBruteForceOffTheSurface) {
  std::mt19937 rng(12);
  std::normal_distribution<double> g(0, 1);
  std::uniform_real_distribution<double> off(-5, 5);
  const Eigen::Vector3d axes(10, 6, 4);
  Eigen::MatrixX3d P(2500, 3);
  for (int i = 0; i < P.rows(); ++i) {
    const Eigen::Vector3d d = Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
    P.row(i) = d.cwiseProduct(axes).transpose();
  }
  const PointTree tree(P);
  int hint = -1;
  for (int k = 0; k < 3000; ++k) {
    const Eigen::Vector3d d = Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
    const Eigen::Vector3d q = d.cwiseProduct(axes) + off(rng) * d;
    Eigen::Index brute = 0;
    const double best = (P.rowwise() - q.transpose()).rowwise().squaredNorm().minCoeff(&brute);
    double d2 = -1;
    hint = tree.nearest(q, hint, &d2);  // the previous query's answer: a far hint as often as a near one
    ASSERT_DOUBLE_EQ(d2, best) << "query " << k;
    ASSERT_DOUBLE_EQ((P.row(hint).transpose() - q).squaredNorm(), best) << "query " << k;
  }
}

TEST(PointTree, ExactPointsAndDuplicatesAreFoundAtZeroDistance) {
  Eigen::MatrixX3d P(5, 3);
  P << 0, 0, 0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 3;
  const PointTree tree(P);
  for (int i = 0; i < 5; ++i) {
    double d2 = -1;
    const int k = tree.nearest(P.row(i).transpose(), -1, &d2);
    EXPECT_EQ(d2, 0.0);
    EXPECT_EQ(P.row(k), P.row(i));
  }
}

TEST(PointTree, RejectsEmptyAndNonFinitePoints) {
  EXPECT_THROW(PointTree(Eigen::MatrixX3d(0, 3)), InvalidInput);
  Eigen::MatrixX3d P = Eigen::MatrixX3d::Zero(4, 3);
  P(2, 1) = std::numeric_limits<double>::quiet_NaN();
  try {
    const PointTree tree(P);
    FAIL() << "no error for a NaN point";
  } catch (const InvalidInput& e) {
    EXPECT_NE(std::string(e.what()).find("point 2"), std::string::npos) << e.what();
  }
}
