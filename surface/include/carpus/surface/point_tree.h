// PointTree: a static kd-tree over a point set (double), for nearest-point queries. Used as the
// cheap proxy of a surface in multi-start ICP (the nearest tessellation vertex and its tangent plane)
// and to flag warm-started feet that a global query must check. Built once, then const: queries are
// thread-safe.
#pragma once

#include <Eigen/Core>
#include <vector>

namespace carpus {

class PointTree {
 public:
  /// Builds the tree over the rows of P (copied). P must be non-empty and finite.
  explicit PointTree(const Eigen::MatrixX3d& P);

  /// Index (row of P) of the point nearest to q, and its squared distance in *d2 when d2 is not null;
  /// ties go to the point found first. `hint` (a row of P, or -1) only speeds the search up: its
  /// distance is the initial bound (e.g. the previous nearest point of a slightly moved query).
  int nearest(const Eigen::Vector3d& q, int hint = -1, double* d2 = nullptr) const;

  int size() const { return static_cast<int>(ids_.size()); }

 private:
  struct Node {
    int begin = 0, end = 0;  // the points of the subtree (tree positions)
    int left = -1, right = -1;
    int dim = -1;  // -1: leaf
    double split = 0;
  };
  int build(const Eigen::MatrixX3d& P, std::vector<int>& idx, int begin, int end);
  void search(int node, const double q[3], double& best, int& bestPos) const;

  std::vector<Node> nodes_;
  std::vector<double> pts_;  // xyz by tree position
  std::vector<int> ids_;     // tree position -> row of P
  std::vector<int> pos_;     // row of P -> tree position
};

}  // namespace carpus
