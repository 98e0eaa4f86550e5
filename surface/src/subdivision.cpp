#include "carpus/surface/subdivision.h"

#include <algorithm>
#include <array>
#include <vector>

#include "carpus/surface/error.h"

namespace carpus {
namespace {

using Triplet = Eigen::Triplet<double>;

SparseMatrix fromTriplets(int rows, int cols, const std::vector<Triplet>& triplets) {
  SparseMatrix m(rows, cols);
  m.setFromTriplets(triplets.begin(), triplets.end());
  m.makeCompressed();
  return m;
}

// A * B for row-major A, B (Gustavson: each row of the product accumulates B's rows, scaled by that
// row's entries of A, in a dense row with a list of the columns touched, then sorted): no
// conversion between storage orders. Each entry sums its terms in the order of A's row, so the
// result does not depend on anything but A and B. Exact zeros are dropped (as prune(0.0) would).
SparseMatrix rowMajorProduct(const SparseMatrix& A, const SparseMatrix& B) {
  CARPUS_ASSERT(A.cols() == B.rows(), "sparse product: inner dimensions differ");
  const Eigen::Index n = A.rows();
  std::vector<double> acc(static_cast<std::size_t>(B.cols()), 0.0);
  std::vector<char> used(static_cast<std::size_t>(B.cols()), 0);
  std::vector<int> touched;
  std::vector<int> outer(static_cast<std::size_t>(n) + 1, 0);
  std::vector<int> inner;
  std::vector<double> value;
  inner.reserve(static_cast<std::size_t>(A.nonZeros()) * 4);
  value.reserve(static_cast<std::size_t>(A.nonZeros()) * 4);
  for (Eigen::Index r = 0; r < n; ++r) {
    for (SparseMatrix::InnerIterator a(A, r); a; ++a)
      for (SparseMatrix::InnerIterator b(B, a.col()); b; ++b) {
        const int c = static_cast<int>(b.col());
        if (!used[static_cast<std::size_t>(c)]) {
          used[static_cast<std::size_t>(c)] = 1;
          touched.push_back(c);
        }
        acc[static_cast<std::size_t>(c)] += a.value() * b.value();
      }
    std::sort(touched.begin(), touched.end());
    for (int c : touched) {
      const double v = acc[static_cast<std::size_t>(c)];
      if (v != 0.0) {
        inner.push_back(c);
        value.push_back(v);
      }
      acc[static_cast<std::size_t>(c)] = 0.0;
      used[static_cast<std::size_t>(c)] = 0;
    }
    touched.clear();
    outer[static_cast<std::size_t>(r) + 1] = static_cast<int>(inner.size());
  }
  SparseMatrix out(n, B.cols());
  out.resizeNonZeros(static_cast<Eigen::Index>(inner.size()));
  std::copy(outer.begin(), outer.end(), out.outerIndexPtr());
  std::copy(inner.begin(), inner.end(), out.innerIndexPtr());
  std::copy(value.begin(), value.end(), out.valuePtr());
  return out;
}

}  // namespace

SubdivisionStep catmullClarkStep(const PolyhedronTopology& T) {
  const int nV = T.nVertices(), nE = T.nEdges(), nF = T.nFaces();
  const int edgeBase = nV, faceBase = nV + nE;
  std::vector<Triplet> w;
  w.reserve(static_cast<std::size_t>(T.nHalfedges()) * 12);

  // Face points: centroid of the face.
  for (int f = 0; f < nF; ++f) {
    const int d = T.faceDegree(f);
    for (int i = 0; i < d; ++i) w.emplace_back(faceBase + f, T.origin(T.faceHalfedge(f) + i), 1.0 / d);
  }
  auto addFacePoint = [&](int row, int f, double weight) {
    const int d = T.faceDegree(f);
    for (int i = 0; i < d; ++i) w.emplace_back(row, T.origin(T.faceHalfedge(f) + i), weight / d);
  };
  // Edge points: interior (v0 + v1 + F0 + F1) / 4, boundary midpoint.
  for (int e = 0; e < nE; ++e) {
    const int h = T.edgeHalfedge(e);
    const int row = edgeBase + e;
    if (T.twin(h) < 0) {
      w.emplace_back(row, T.origin(h), 0.5);
      w.emplace_back(row, T.target(h), 0.5);
    } else {
      w.emplace_back(row, T.origin(h), 0.25);
      w.emplace_back(row, T.target(h), 0.25);
      addFacePoint(row, T.face(h), 0.25);
      addFacePoint(row, T.face(T.twin(h)), 0.25);
    }
  }
  // Vertex points: interior ((n-2) v + (1/n) sum e_j + (1/n) sum F_j) / n, boundary (b- + 6 v + b+)/8.
  for (int v = 0; v < nV; ++v) {
    const std::vector<int> out = T.outgoingHalfedges(v);
    if (T.isBoundaryVertex(v)) {
      // First outgoing half-edge is on the boundary; the incoming boundary half-edge is prev of the last.
      const int hOut = out.front();
      const int hIn = T.prev(out.back());
      w.emplace_back(v, v, 0.75);
      w.emplace_back(v, T.target(hOut), 0.125);
      w.emplace_back(v, T.origin(hIn), 0.125);
    } else {
      const double n = static_cast<double>(out.size());
      w.emplace_back(v, v, (n - 2.0) / n);
      for (int h : out) {
        w.emplace_back(v, T.target(h), 1.0 / (n * n));
        addFacePoint(v, T.face(h), 1.0 / (n * n));
      }
    }
  }

  // Refined faces.
  std::vector<std::vector<int>> quads;
  quads.reserve(T.nHalfedges());
  for (int f = 0; f < nF; ++f) {
    const int d = T.faceDegree(f);
    const int h0 = T.faceHalfedge(f);
    for (int i = 0; i < d; ++i) {
      const int h = h0 + i;
      const int hPrev = h0 + (i + d - 1) % d;
      quads.push_back({T.origin(h), edgeBase + T.edge(h), faceBase + f, edgeBase + T.edge(hPrev)});
    }
  }
  PolyhedronTopology refined(nV + nE + nF, quads, "Catmull-Clark refinement");
  return {std::move(refined), fromTriplets(nV + nE + nF, nV, w)};
}

SubdivisionStep catmullClark(const PolyhedronTopology& coarse, int levels) {
  if (levels < 1) CARPUS_THROW_INPUT("Catmull-Clark levels must be >= 1, got ", levels);
  SubdivisionStep result = catmullClarkStep(coarse);
  for (int l = 1; l < levels; ++l) {
    SubdivisionStep next = catmullClarkStep(result.topology);
    SparseMatrix R = rowMajorProduct(next.matrix, result.matrix);
    result = SubdivisionStep{std::move(next.topology), std::move(R)};
  }
  return result;
}

SparseMatrix limitStencils(const PolyhedronTopology& T) {
  if (!T.isAllQuads()) CARPUS_THROW_INPUT("limit stencils need an all-quad polyhedron");
  std::vector<Triplet> w;
  for (int v = 0; v < T.nVertices(); ++v) {
    const std::vector<int> out = T.outgoingHalfedges(v);
    if (T.isBoundaryVertex(v)) {
      w.emplace_back(v, v, 4.0 / 6.0);
      w.emplace_back(v, T.target(out.front()), 1.0 / 6.0);
      w.emplace_back(v, T.origin(T.prev(out.back())), 1.0 / 6.0);
    } else {
      const double n = static_cast<double>(out.size());
      const double denom = n * (n + 5.0);
      w.emplace_back(v, v, n * n / denom);
      for (int h : out) {
        w.emplace_back(v, T.target(h), 4.0 / denom);
        w.emplace_back(v, T.target(T.next(h)), 1.0 / denom);  // diagonal corner of the quad
      }
    }
  }
  return fromTriplets(T.nVertices(), T.nVertices(), w);
}

LimitSamples sampleLimitSurface(const PolyhedronTopology& quads, int depth) {
  if (!quads.isAllQuads()) CARPUS_THROW_INPUT("limit sampling needs an all-quad polyhedron");
  if (depth < 0 || depth > 8) CARPUS_THROW_INPUT("limit sampling depth must be in [0, 8], got ", depth);
  // Each refined quad remembers where it lies in its manifold quad: corner 0 at `origin`, corner 1 at
  // origin + axisS, corner 3 at origin + axisT (manifold (s, t) coordinates, exact dyadic numbers).
  struct Frame {
    int quad;
    std::array<double, 2> origin, axisS, axisT;
  };
  std::vector<Frame> frames(quads.nFaces());
  for (int q = 0; q < quads.nFaces(); ++q) frames[q] = Frame{q, {0, 0}, {1, 0}, {0, 1}};

  PolyhedronTopology topo = quads;
  SparseMatrix R;  // refined x manifold
  bool haveR = false;
  for (int l = 0; l < depth; ++l) {
    SubdivisionStep step = catmullClarkStep(topo);
    std::vector<Frame> childFrames(step.topology.nFaces());
    for (int q = 0; q < topo.nFaces(); ++q) {
      const Frame& F = frames[q];
      std::array<std::array<double, 2>, 4> P;
      for (int c = 0; c < 2; ++c) {
        P[0][c] = F.origin[c];
        P[1][c] = F.origin[c] + F.axisS[c];
        P[2][c] = F.origin[c] + F.axisS[c] + F.axisT[c];
        P[3][c] = F.origin[c] + F.axisT[c];
      }
      for (int i = 0; i < 4; ++i) {
        Frame C;
        C.quad = F.quad;
        for (int c = 0; c < 2; ++c) {
          C.origin[c] = P[i][c];
          C.axisS[c] = 0.5 * (P[(i + 1) % 4][c] - P[i][c]);
          C.axisT[c] = 0.5 * (P[(i + 3) % 4][c] - P[i][c]);
        }
        childFrames[4 * q + i] = C;
      }
    }
    frames = std::move(childFrames);
    if (haveR) {
      SparseMatrix next = rowMajorProduct(step.matrix, R);
      R = std::move(next);
    } else {
      R = step.matrix;
      haveR = true;
    }
    topo = std::move(step.topology);
  }

  LimitSamples out;
  out.sites.assign(topo.nVertices(), SurfacePoint{});
  std::vector<char> assigned(topo.nVertices(), 0);
  for (int q = 0; q < topo.nFaces(); ++q) {
    const Frame& F = frames[q];
    for (int k = 0; k < 4; ++k) {
      const int v = topo.origin(topo.faceHalfedge(q) + k);
      if (assigned[v]) continue;
      assigned[v] = 1;
      const double a = (k == 1 || k == 2) ? 1.0 : 0.0;
      const double b = (k == 2 || k == 3) ? 1.0 : 0.0;
      out.sites[v] = SurfacePoint{F.quad, F.origin[0] + a * F.axisS[0] + b * F.axisT[0],
                                  F.origin[1] + a * F.axisS[1] + b * F.axisT[1]};
    }
  }
  const SparseMatrix L = limitStencils(topo);
  out.weights = haveR ? rowMajorProduct(L, R) : L;
  return out;
}

}  // namespace carpus
