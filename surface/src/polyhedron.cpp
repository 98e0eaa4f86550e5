#include "carpus/surface/polyhedron.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numeric>

#include "carpus/surface/error.h"
#include "carpus/surface/mesh_io.h"

namespace carpus {

PolyhedronTopology::PolyhedronTopology(int nVertices, const std::vector<std::vector<int>>& faces,
                                       const std::string& context)
    : nVertices_(nVertices), faces_(faces) {
  if (nVertices <= 0) CARPUS_THROW_INPUT(context, ": has no vertices");
  if (faces.empty()) CARPUS_THROW_INPUT(context, ": has no faces");

  // Faces: size, range, repeated vertices.
  std::size_t nHalf = 0;
  for (std::size_t f = 0; f < faces.size(); ++f) {
    const auto& face = faces[f];
    if (face.size() < 3)
      CARPUS_THROW_INPUT(context, ": face ", f, " has ", face.size(),
                         " vertices; faces need at least 3");
    for (int v : face)
      if (v < 0 || v >= nVertices)
        CARPUS_THROW_INPUT(context, ": face ", f, " has vertex index ", v, " but there are ",
                           nVertices, " vertices");
    // The smallest repeated vertex, if any (small faces pairwise, with no copy; large ones sorted).
    int dup = -1;
    if (face.size() <= 32) {
      for (std::size_t i = 0; i < face.size(); ++i)
        for (std::size_t j = i + 1; j < face.size(); ++j)
          if (face[i] == face[j] && (dup < 0 || face[i] < dup)) dup = face[i];
    } else {
      std::vector<int> sorted = face;
      std::sort(sorted.begin(), sorted.end());
      const auto it = std::adjacent_find(sorted.begin(), sorted.end());
      if (it != sorted.end()) dup = *it;
    }
    if (dup >= 0) CARPUS_THROW_INPUT(context, ": face ", f, " has a repeated vertex ", dup);
    nHalf += face.size();
  }

  origin_.resize(nHalf);
  next_.resize(nHalf);
  prev_.resize(nHalf);
  twin_.assign(nHalf, -1);
  face_.resize(nHalf);
  edge_.assign(nHalf, -1);
  faceHalfedge_.resize(faces.size());
  faceDegree_.resize(faces.size());
  {
    int h = 0;
    for (std::size_t f = 0; f < faces.size(); ++f) {
      const auto& face = faces[f];
      const int n = static_cast<int>(face.size());
      faceHalfedge_[f] = h;
      faceDegree_[f] = n;
      for (int i = 0; i < n; ++i) {
        const int hi = h + i;
        origin_[hi] = face[i];
        next_[hi] = h + (i + 1) % n;
        prev_[hi] = h + (i + n - 1) % n;
        face_[hi] = static_cast<int>(f);
      }
      h += n;
    }
  }
  // The half-edges leaving each vertex, in index order (compressed rows): edge lookups scan one
  // vertex's few outgoing half-edges instead of hashing every edge.
  std::vector<int> outStart(static_cast<std::size_t>(nVertices) + 1, 0), outList(nHalf);
  for (std::size_t hi = 0; hi < nHalf; ++hi) ++outStart[static_cast<std::size_t>(origin_[hi]) + 1];
  for (int v = 0; v < nVertices; ++v) outStart[v + 1] += outStart[v];
  {
    std::vector<int> fill(outStart.begin(), outStart.end() - 1);
    for (std::size_t hi = 0; hi < nHalf; ++hi) outList[fill[origin_[hi]]++] = static_cast<int>(hi);
  }
  auto target = [&](int hi) { return origin_[next_[hi]]; };

  // Non-manifold edges: an undirected edge used by more than two faces, reported at its third use
  // in face order (the first such use), with the faces of its first three uses.
  for (int hi = 0; hi < static_cast<int>(nHalf); ++hi) {
    const int a = origin_[hi], b = target(hi);
    int earlier[2], n = 0;
    for (int k = outStart[a]; k < outStart[a + 1] && outList[k] < hi; ++k)
      if (target(outList[k]) == b && n < 2) earlier[n++] = outList[k];
    for (int k = outStart[b]; k < outStart[b + 1] && outList[k] < hi; ++k)
      if (target(outList[k]) == a) {
        if (n < 2) {
          earlier[n++] = outList[k];
        } else if (outList[k] < earlier[1]) {  // keep the two smallest indices
          earlier[1] = outList[k];
        }
        if (n == 2 && earlier[1] < earlier[0]) std::swap(earlier[0], earlier[1]);
      }
    if (n == 2)
      CARPUS_THROW_INPUT(context, ": edge (", std::min(a, b), ", ", std::max(a, b),
                         ") is non-manifold: shared by faces ", face_[earlier[0]], ", ", face_[earlier[1]],
                         " and ", face_[hi], "; a manifold edge has at most 2 faces");
  }

  // Orientation: no directed edge twice; the first repeat in face order is reported.
  for (int hi = 0; hi < static_cast<int>(nHalf); ++hi) {
    const int a = origin_[hi], b = target(hi);
    for (int k = outStart[a]; k < outStart[a + 1] && outList[k] < hi; ++k)
      if (target(outList[k]) == b)
        CARPUS_THROW_INPUT(context, ": faces ", face_[outList[k]], " and ", face_[hi], " traverse edge ", a, "->",
                           b, " in the same direction (inconsistent orientation)");
  }

  // Twins and undirected edges. An undirected edge with more than 2 faces necessarily repeats a
  // direction, which was reported above; here every directed edge has at most one twin.
  for (int hi = 0; hi < static_cast<int>(nHalf); ++hi) {
    const int a = origin_[hi], b = target(hi);
    for (int k = outStart[b]; k < outStart[b + 1]; ++k)
      if (target(outList[k]) == a) {
        twin_[hi] = outList[k];
        break;
      }
  }
  for (int hi = 0; hi < static_cast<int>(nHalf); ++hi) {
    if (edge_[hi] >= 0) continue;
    edge_[hi] = nEdges_;
    edgeHalfedge_.push_back(hi);
    if (twin_[hi] >= 0) edge_[twin_[hi]] = nEdges_;
    ++nEdges_;
  }

  // Vertices: one fan of faces each (manifold vertex), no isolated vertices.
  vertexHalfedge_.assign(nVertices, -1);
  valence_.assign(nVertices, 0);
  boundaryVertex_.assign(nVertices, 0);
  for (int v = 0; v < nVertices; ++v) {
    const int* outBegin = outList.data() + outStart[v];
    const int* outEnd = outList.data() + outStart[v + 1];
    const std::size_t nOut = static_cast<std::size_t>(outEnd - outBegin);
    if (nOut == 0) CARPUS_THROW_INPUT(context, ": vertex ", v, " is used by no face (isolated)");
    int start = *outBegin;
    int nBoundaryOut = 0;
    for (const int* ho = outBegin; ho != outEnd; ++ho)
      if (twin_[*ho] < 0) {
        start = *ho;
        ++nBoundaryOut;
      }
    if (nBoundaryOut > 1)
      CARPUS_THROW_INPUT(context, ": vertex ", v, " is non-manifold: ", nBoundaryOut,
                         " separate fans of faces meet there");
    int count = 0;
    int cur = start;
    do {
      ++count;
      cur = twin_[prev_[cur]];
    } while (cur >= 0 && cur != start && count <= static_cast<int>(nOut));
    if (count != static_cast<int>(nOut))
      CARPUS_THROW_INPUT(context, ": vertex ", v,
                         " is non-manifold: its faces form more than one fan (", count, " of ",
                         nOut, " faces are reached around it)");
    vertexHalfedge_[v] = start;
    valence_[v] = count;
    boundaryVertex_[v] = nBoundaryOut > 0;
  }

  // Boundary loops.
  std::vector<char> seen(nHalf, 0);
  for (int hi = 0; hi < static_cast<int>(nHalf); ++hi) {
    if (twin_[hi] >= 0 || seen[hi]) continue;
    ++nBoundaryLoops_;
    int cur = hi;
    // Next boundary half-edge along the loop: the boundary half-edge leaving target(cur).
    while (!seen[cur]) {
      seen[cur] = 1;
      cur = vertexHalfedge_[origin_[next_[cur]]];
    }
  }

  // Components and genus: chi_c = 2 - 2 g_c - b_c per component.
  std::vector<int> comp(faces.size(), -1);
  std::vector<int> stack;
  std::vector<int> compOfVertex(nVertices, -1);
  for (std::size_t f0 = 0; f0 < faces.size(); ++f0) {
    if (comp[f0] >= 0) continue;
    const int c = nComponents_++;
    stack.assign(1, static_cast<int>(f0));
    comp[f0] = c;
    while (!stack.empty()) {
      const int f = stack.back();
      stack.pop_back();
      for (int i = 0; i < faceDegree_[f]; ++i) {
        const int hi = faceHalfedge_[f] + i;
        compOfVertex[origin_[hi]] = c;
        const int t = twin_[hi];
        if (t >= 0 && comp[face_[t]] < 0) {
          comp[face_[t]] = c;
          stack.push_back(face_[t]);
        }
      }
    }
  }
  std::vector<long> chi(nComponents_, 0), loops(nComponents_, 0);
  for (int v = 0; v < nVertices; ++v) chi[compOfVertex[v]] += 1;
  for (int e = 0; e < nEdges_; ++e) chi[comp[face_[edgeHalfedge_[e]]]] -= 1;
  for (std::size_t f = 0; f < faces.size(); ++f) chi[comp[f]] += 1;
  std::fill(seen.begin(), seen.end(), 0);
  for (int hi = 0; hi < static_cast<int>(nHalf); ++hi) {
    if (twin_[hi] >= 0 || seen[hi]) continue;
    loops[comp[face_[hi]]] += 1;
    int cur = hi;
    while (!seen[cur]) {
      seen[cur] = 1;
      cur = vertexHalfedge_[origin_[next_[cur]]];
    }
  }
  genus_ = 0;
  for (int c = 0; c < nComponents_; ++c) genus_ += static_cast<int>((2 - chi[c] - loops[c]) / 2);
}

bool PolyhedronTopology::isAllQuads() const {
  return std::all_of(faceDegree_.begin(), faceDegree_.end(), [](int d) { return d == 4; });
}

std::vector<int> PolyhedronTopology::faceVertices(int f) const {
  std::vector<int> out(faceDegree_[f]);
  for (int i = 0; i < faceDegree_[f]; ++i) out[i] = origin_[faceHalfedge_[f] + i];
  return out;
}

std::vector<int> PolyhedronTopology::outgoingHalfedges(int v) const {
  std::vector<int> out;
  out.reserve(valence_[v]);
  int cur = vertexHalfedge_[v];
  do {
    out.push_back(cur);
    cur = twin_[prev_[cur]];
  } while (cur >= 0 && cur != vertexHalfedge_[v]);
  return out;
}

Polyhedron Polyhedron::fromMesh(const PolygonMesh& mesh, const std::string& context) {
  const Eigen::MatrixX3d& P = mesh.vertices;
  for (int v = 0; v < P.rows(); ++v)
    if (!P.row(v).allFinite())
      CARPUS_THROW_INPUT(context, ": vertex ", v, " has a non-finite coordinate (", P(v, 0), ", ",
                         P(v, 1), ", ", P(v, 2), ")");
  PolyhedronTopology topo(static_cast<int>(P.rows()), mesh.faces, context);
  // Degenerate faces: zero area (Newell normal) or coincident consecutive vertices, relative to
  // the size of the whole polyhedron.
  const double diag = (P.colwise().maxCoeff() - P.colwise().minCoeff()).norm();
  const double tol = 1e-12 * diag * diag;
  for (int f = 0; f < topo.nFaces(); ++f) {
    const auto& face = mesh.faces[f];
    Eigen::Vector3d n = Eigen::Vector3d::Zero();
    for (std::size_t i = 0; i < face.size(); ++i) {
      const Eigen::Vector3d a = P.row(face[i]);
      const Eigen::Vector3d b = P.row(face[(i + 1) % face.size()]);
      if ((a - b).squaredNorm() <= tol)
        CARPUS_THROW_INPUT(context, ": face ", f, " is degenerate: its vertices ", face[i], " and ",
                           face[(i + 1) % face.size()], " coincide");
      n += a.cross(b);
    }
    if (0.5 * n.norm() <= tol) CARPUS_THROW_INPUT(context, ": face ", f, " is degenerate (area 0)");
  }
  return Polyhedron{std::move(topo), P};
}

PolygonMesh Polyhedron::toMesh() const {
  PolygonMesh m;
  m.vertices = positions;
  m.faces = topology.faces();
  return m;
}

Polyhedron readPolyhedron(const std::string& path) {
  return Polyhedron::fromMesh(readMesh(path), path);
}

}  // namespace carpus
