#include "carpus/surface/point_tree.h"

#include <algorithm>
#include <limits>
#include <numeric>

#include "carpus/surface/error.h"

namespace carpus {

namespace {
constexpr int kLeaf = 8;
constexpr double kInf = std::numeric_limits<double>::infinity();
}  // namespace

PointTree::PointTree(const Eigen::MatrixX3d& P) {
  const int n = static_cast<int>(P.rows());
  if (n == 0) CARPUS_THROW_INPUT("PointTree: no points");
  for (int i = 0; i < n; ++i)
    if (!P.row(i).allFinite()) CARPUS_THROW_INPUT("PointTree: point ", i, " has a non-finite coordinate");
  std::vector<int> idx(n);
  std::iota(idx.begin(), idx.end(), 0);
  nodes_.reserve(2 * static_cast<std::size_t>(n / kLeaf + 1));
  build(P, idx, 0, n);
  pts_.resize(3 * static_cast<std::size_t>(n));
  ids_ = idx;
  pos_.resize(n);
  for (int i = 0; i < n; ++i) {
    pos_[idx[i]] = i;
    for (int c = 0; c < 3; ++c) pts_[3 * static_cast<std::size_t>(i) + c] = P(idx[i], c);
  }
}

int PointTree::build(const Eigen::MatrixX3d& P, std::vector<int>& idx, int begin, int end) {
  const int id = static_cast<int>(nodes_.size());
  nodes_.push_back(Node{begin, end});
  if (end - begin <= kLeaf) return id;
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(kInf), hi = Eigen::Vector3d::Constant(-kInf);
  for (int i = begin; i < end; ++i) {
    lo = lo.cwiseMin(P.row(idx[i]).transpose());
    hi = hi.cwiseMax(P.row(idx[i]).transpose());
  }
  int dim = 0;
  (hi - lo).maxCoeff(&dim);
  const int mid = (begin + end) / 2;
  std::nth_element(idx.begin() + begin, idx.begin() + mid, idx.begin() + end,
                   [&](int a, int b) { return P(a, dim) < P(b, dim) || (P(a, dim) == P(b, dim) && a < b); });
  const double split = P(idx[mid], dim);
  const int left = build(P, idx, begin, mid);
  const int right = build(P, idx, mid, end);
  Node& node = nodes_[id];
  node.dim = dim;
  node.split = split;
  node.left = left;
  node.right = right;
  return id;
}

int PointTree::nearest(const Eigen::Vector3d& x, int hint, double* d2out) const {
  const double q[3] = {x[0], x[1], x[2]};
  double best = kInf;
  int bestPos = 0;
  if (hint >= 0 && hint < size()) {
    bestPos = pos_[hint];
    const double* p = &pts_[3 * static_cast<std::size_t>(bestPos)];
    const double dx = q[0] - p[0], dy = q[1] - p[1], dz = q[2] - p[2];
    best = dx * dx + dy * dy + dz * dz;
  }
  search(0, q, best, bestPos);
  if (d2out) *d2out = best;
  return ids_[bestPos];
}

void PointTree::search(int id, const double q[3], double& best, int& bestPos) const {
  const Node& node = nodes_[id];
  if (node.dim < 0) {
    for (int i = node.begin; i < node.end; ++i) {
      const double* p = &pts_[3 * static_cast<std::size_t>(i)];
      const double dx = q[0] - p[0], dy = q[1] - p[1], dz = q[2] - p[2];
      const double d2 = dx * dx + dy * dy + dz * dz;
      if (d2 < best) {
        best = d2;
        bestPos = i;
      }
    }
    return;
  }
  const double diff = q[node.dim] - node.split;
  const int nearChild = diff < 0 ? node.left : node.right;
  const int farChild = diff < 0 ? node.right : node.left;
  search(nearChild, q, best, bestPos);
  if (diff * diff < best) search(farChild, q, best, bestPos);
}

}  // namespace carpus
