#include "carpus/surface/tessellation.h"

#include <tbb/parallel_for.h>

#include "carpus/surface/error.h"

namespace carpus {

Tessellation tessellate(const ManifoldSurface& S, int N) {
  if (N < 1 || N > 256) CARPUS_THROW_INPUT("tessellation resolution must be in [1, 256], got ", N);
  const PolyhedronTopology& M = S.topology().manifold;
  const int nV = M.nVertices(), nE = M.nEdges(), nQ = M.nFaces();
  const int edgeBase = nV;
  const int interiorBase = nV + nE * (N - 1);
  const int total = interiorBase + nQ * (N - 1) * (N - 1);

  Tessellation out;
  out.resolution = N;
  out.sites.assign(total, SurfacePoint{});
  static const int cornerS[4] = {0, 1, 1, 0}, cornerT[4] = {0, 0, 1, 1};

  // Vertex id of grid point (i, j) of quad q, 0 <= i, j <= N.
  auto vertexId = [&](int q, int i, int j) -> int {
    const int h0 = M.faceHalfedge(q);
    for (int k = 0; k < 4; ++k)
      if (i == cornerS[k] * N && j == cornerT[k] * N) return M.origin(h0 + k);
    int k = -1, a = 0;  // edge k of the quad (corner k -> k+1) at a / N from corner k
    if (j == 0) k = 0, a = i;
    else if (i == N) k = 1, a = j;
    else if (j == N) k = 2, a = N - i;
    else if (i == 0) k = 3, a = N - j;
    if (k < 0) return interiorBase + q * (N - 1) * (N - 1) + (i - 1) * (N - 1) + (j - 1);
    const int h = h0 + k;
    const int e = M.edge(h);
    const int along = (M.edgeHalfedge(e) == h) ? a : N - a;
    return edgeBase + e * (N - 1) + (along - 1);
  };

  std::vector<int> tri;
  tri.reserve(static_cast<std::size_t>(nQ) * N * N * 6);
  for (int q = 0; q < nQ; ++q) {
    for (int i = 0; i <= N; ++i)
      for (int j = 0; j <= N; ++j) {
        const int id = vertexId(q, i, j);
        if (out.sites[id].quad < 0) out.sites[id] = SurfacePoint{q, static_cast<double>(i) / N, static_cast<double>(j) / N};
      }
    for (int i = 0; i < N; ++i)
      for (int j = 0; j < N; ++j) {
        const int a = vertexId(q, i, j), b = vertexId(q, i + 1, j), c = vertexId(q, i + 1, j + 1),
                  d = vertexId(q, i, j + 1);
        // Alternate the diagonal so that the pattern is symmetric under the quad's rotations.
        if ((i + j) % 2 == 0) {
          tri.insert(tri.end(), {a, b, c, a, c, d});
        } else {
          tri.insert(tri.end(), {a, b, d, b, c, d});
        }
        out.triangleQuad.push_back(q);
        out.triangleQuad.push_back(q);
      }
  }
  out.mesh.vertices.resize(total, 3);
  out.mesh.normals.resize(total, 3);
  tbb::parallel_for(0, total, [&](int v) {
    out.mesh.vertices.row(v) = S.position(out.sites[v]).transpose();
    out.mesh.normals.row(v) = S.normal(out.sites[v]).transpose();
  });
  out.mesh.faces.resize(tri.size() / 3);
  for (std::size_t f = 0; f < out.mesh.faces.size(); ++f)
    out.mesh.faces[f] = {tri[3 * f], tri[3 * f + 1], tri[3 * f + 2]};
  return out;
}

}  // namespace carpus
