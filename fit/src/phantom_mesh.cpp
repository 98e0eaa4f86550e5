// Truth mesh of a phantom: marching tetrahedra with exact edge roots.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <unordered_map>

#include "carpus/fit/phantom.h"

namespace carpus::fit {

namespace {

/// Root of F on the segment a -> b with F(a) < 0 < F(b): safeguarded Newton in t.
Eigen::Vector3d edgeRoot(const PhantomShape& shape, const Eigen::Vector3d& a, double fa,
                         const Eigen::Vector3d& b, double fb) {
  const Eigen::Vector3d d = b - a;
  double lo = 0, hi = 1;
  double t = fa / (fa - fb);
  for (int it = 0; it < 100; ++it) {
    Eigen::Vector3d g;
    const double f = shape.valueAndGradient(a + t * d, g);
    if (f == 0) break;
    if (f < 0) lo = t; else hi = t;
    const double df = g.dot(d);
    double tn = df != 0 ? t - f / df : 0.5 * (lo + hi);
    if (!(tn > lo && tn < hi)) tn = 0.5 * (lo + hi);
    const bool done = std::abs(tn - t) < 1e-16 || hi - lo < 1e-16;
    t = tn;
    if (done) break;
  }
  return a + t * d;
}

}  // namespace

PolygonMesh truthMesh(const PhantomShape& shape, double h) {
  if (!(h >= 0.05 && h <= 5.0))
    CARPUS_THROW_INPUT("truthMesh(", shape.name(), "): spacing is ", h, " mm; expected a value in [0.05, 5]");
  const Eigen::AlignedBox3d& box = shape.boundingBox();
  const bool open = shape.isOpen();
  const double margin = 2 * h;
  Eigen::Vector3d o = box.min().array() - margin;
  if (open) o.z() = shape.cutHeight();
  std::array<std::int64_t, 3> n{};
  for (int i = 0; i < 3; ++i)
    n[i] = static_cast<std::int64_t>(std::ceil((box.max()(i) + margin - o(i)) / h)) + 1;
  const std::int64_t nx = n[0], ny = n[1], nz = n[2], nAll = nx * ny * nz;
  auto index = [&](std::int64_t i, std::int64_t j, std::int64_t k) { return i + nx * (j + ny * k); };
  auto gridPoint = [&](std::int64_t id) {
    const std::int64_t i = id % nx, j = (id / nx) % ny, k = id / (nx * ny);
    Eigen::Vector3d p = o + h * Eigen::Vector3d(double(i), double(j), double(k));
    if (open && k == 0) p.z() = shape.cutHeight();
    return p;
  };

  // 1. F on the grid.
  std::vector<double> F(static_cast<std::size_t>(nAll));
  tbb::parallel_for(tbb::blocked_range<std::int64_t>(0, nz), [&](const tbb::blocked_range<std::int64_t>& r) {
    for (std::int64_t k = r.begin(); k != r.end(); ++k)
      for (std::int64_t j = 0; j < ny; ++j)
        for (std::int64_t i = 0; i < nx; ++i) {
          const std::int64_t id = index(i, j, k);
          F[id] = shape.value(gridPoint(id));
        }
  });

  // 2. Nudge grid vertices with |F| < delta off the surface (on their own side, along the gradient;
  //    in the cut plane for its vertices) so that every edge root is well inside its edge.
  const double delta = 0.02 * h;
  std::vector<std::int64_t> near;
  for (std::int64_t id = 0; id < nAll; ++id)
    if (std::abs(F[id]) < delta) near.push_back(id);
  std::vector<Eigen::Vector3d> nearPos(near.size());
  tbb::parallel_for(std::size_t(0), near.size(), [&](std::size_t q) {
    const std::int64_t id = near[q];
    const bool inPlane = open && id / (nx * ny) == 0;
    Eigen::Vector3d p = gridPoint(id);
    const double target = (F[id] < 0 ? -1.5 : 1.5) * delta;
    for (int it = 0; it < 20; ++it) {
      Eigen::Vector3d g;
      const double f = shape.valueAndGradient(p, g);
      if (std::abs(f) >= delta && (f < 0) == (target < 0)) break;
      if (inPlane) g.z() = 0;
      p += (target - f) / g.squaredNorm() * g;
    }
    if (inPlane) p.z() = shape.cutHeight();
    nearPos[q] = p;
  });
  std::unordered_map<std::int64_t, Eigen::Vector3d> moved;
  moved.reserve(near.size() * 2);
  for (std::size_t q = 0; q < near.size(); ++q) {
    moved.emplace(near[q], nearPos[q]);
    F[near[q]] = shape.value(nearPos[q]);
  }
  auto position = [&](std::int64_t id) {
    const auto it = moved.find(id);
    return it != moved.end() ? it->second : gridPoint(id);
  };

  // 3. Marching tetrahedra: 6 Kuhn tetrahedra per cube along its 0-7 diagonal (consistent across
  //    cubes). Edge vertices are keyed by (lower grid vertex, corner-offset mask).
  std::unordered_map<std::int64_t, int> edgeVertex;
  std::vector<std::array<std::int64_t, 2>> edges;  // (inside end, outside end)
  struct Poly {
    std::array<int, 4> v;
    int n;
    Eigen::Vector3d outward;  // from the inside corners' centroid to the outside ones'
  };
  std::vector<Poly> polys;
  static const int kTets[6][4] = {{0, 1, 3, 7}, {0, 1, 5, 7}, {0, 2, 3, 7},
                                  {0, 2, 6, 7}, {0, 4, 5, 7}, {0, 4, 6, 7}};
  std::array<std::int64_t, 8> cornerOffset{};
  for (int c = 0; c < 8; ++c) cornerOffset[c] = index(c & 1, (c >> 1) & 1, (c >> 2) & 1);
  auto vertexOn = [&](std::int64_t base, int ca, int cb) {
    // ca, cb corners of the cube; along a Kuhn path one mask contains the other.
    const int lo = (ca & cb) == ca ? ca : cb, hi = lo == ca ? cb : ca;
    const std::int64_t key = (base + cornerOffset[lo]) * 8 + (lo ^ hi);
    const auto [it, inserted] = edgeVertex.emplace(key, static_cast<int>(edges.size()));
    if (inserted) {
      const std::int64_t ga = base + cornerOffset[ca], gb = base + cornerOffset[cb];
      edges.push_back(F[ga] < 0 ? std::array<std::int64_t, 2>{ga, gb} : std::array<std::int64_t, 2>{gb, ga});
    }
    return it->second;
  };
  for (std::int64_t k = 0; k + 1 < nz; ++k)
    for (std::int64_t j = 0; j + 1 < ny; ++j)
      for (std::int64_t i = 0; i + 1 < nx; ++i) {
        const std::int64_t base = index(i, j, k);
        int mask = 0;
        for (int c = 0; c < 8; ++c)
          if (F[base + cornerOffset[c]] < 0) mask |= 1 << c;
        if (mask == 0 || mask == 255) continue;
        for (const auto& tet : kTets) {
          int ins[4], outs[4], ni = 0, no = 0;
          for (int c : tet) (mask >> c & 1 ? ins[ni++] : outs[no++]) = c;
          if (ni == 0 || no == 0) continue;
          Eigen::Vector3d ci = Eigen::Vector3d::Zero(), co = Eigen::Vector3d::Zero();
          for (int q = 0; q < ni; ++q) ci += position(base + cornerOffset[ins[q]]);
          for (int q = 0; q < no; ++q) co += position(base + cornerOffset[outs[q]]);
          Poly p;
          p.outward = co / no - ci / ni;
          if (ni == 1 || no == 1) {
            const int lone = ni == 1 ? ins[0] : outs[0];
            const int* other = ni == 1 ? outs : ins;
            p.n = 3;
            for (int q = 0; q < 3; ++q) p.v[q] = vertexOn(base, lone, other[q]);
          } else {
            // Cyclic: (i0,o0), (i0,o1), (i1,o1), (i1,o0).
            p.n = 4;
            p.v = {vertexOn(base, ins[0], outs[0]), vertexOn(base, ins[0], outs[1]),
                   vertexOn(base, ins[1], outs[1]), vertexOn(base, ins[1], outs[0])};
          }
          polys.push_back(p);
        }
      }

  // 4. Exact roots on the edges.
  PolygonMesh mesh;
  const Eigen::Index nv = static_cast<Eigen::Index>(edges.size());
  mesh.vertices.resize(nv, 3);
  mesh.normals.resize(nv, 3);
  tbb::parallel_for(Eigen::Index(0), nv, [&](Eigen::Index e) {
    const auto [a, b] = edges[e];
    const Eigen::Vector3d p = edgeRoot(shape, position(a), F[a], position(b), F[b]);
    mesh.vertices.row(e) = p;
    mesh.normals.row(e) = shape.gradient(p).normalized();
  });

  // 5. Outward triangles; quads split along their shorter diagonal.
  auto P = [&](int v) { return Eigen::Vector3d(mesh.vertices.row(v)); };
  auto addTriangle = [&](int a, int b, int c, const Eigen::Vector3d& outward) {
    const Eigen::Vector3d nrm = (P(b) - P(a)).cross(P(c) - P(a));
    if (nrm.dot(outward) >= 0) mesh.faces.push_back({a, b, c});
    else mesh.faces.push_back({a, c, b});
  };
  mesh.faces.reserve(polys.size() * 2);
  for (const Poly& p : polys) {
    if (p.n == 3) {
      addTriangle(p.v[0], p.v[1], p.v[2], p.outward);
    } else if ((P(p.v[0]) - P(p.v[2])).squaredNorm() <= (P(p.v[1]) - P(p.v[3])).squaredNorm()) {
      addTriangle(p.v[0], p.v[1], p.v[2], p.outward);
      addTriangle(p.v[0], p.v[2], p.v[3], p.outward);
    } else {
      addTriangle(p.v[0], p.v[1], p.v[3], p.outward);
      addTriangle(p.v[1], p.v[2], p.v[3], p.outward);
    }
  }
  return mesh;
}

}  // namespace carpus::fit
