// Small generator polyhedra made in code for the surface tests: voxel surfaces of genus 0, 1, 2,
// a tube closed at one end (open boundary), an octahedron (triangles) and a prism (mixed faces).
#pragma once

#include <array>
#include <cmath>
#include <map>
#include <random>
#include <set>
#include <tuple>
#include <vector>

#include "carpus/surface/manifold_surface.h"
#include "carpus/surface/mesh.h"
#include "carpus/surface/polyhedron.h"

namespace carpus::test {

/// Boundary surface of a union of unit voxels at integer cells (x, y, z): outward quads.
inline PolygonMesh voxelSurface(const std::vector<std::array<int, 3>>& cells, double size = 10.0) {
  std::set<std::array<int, 3>> filled(cells.begin(), cells.end());
  std::map<std::array<int, 3>, int> vid;
  PolygonMesh mesh;
  std::vector<Eigen::Vector3d> pts;
  auto vertex = [&](int x, int y, int z) {
    std::array<int, 3> key{x, y, z};
    auto it = vid.find(key);
    if (it != vid.end()) return it->second;
    const int id = static_cast<int>(pts.size());
    pts.emplace_back(size * x, size * y, size * z);
    vid[key] = id;
    return id;
  };
  for (const auto& c : cells) {
    for (int axis = 0; axis < 3; ++axis)
      for (int dir = -1; dir <= 1; dir += 2) {
        std::array<int, 3> nb = c;
        nb[axis] += dir;
        if (filled.count(nb)) continue;
        // Face on the side `dir` of `axis`; the other two axes a, b with (axis, a, b) cyclic.
        const int a = (axis + 1) % 3, b = (axis + 2) % 3;
        std::array<int, 3> o = c;
        if (dir > 0) o[axis] += 1;
        auto corner = [&](int da, int db) {
          std::array<int, 3> p = o;
          p[a] += da;
          p[b] += db;
          return vertex(p[0], p[1], p[2]);
        };
        // Counter-clockwise seen from outside: (a, b) is right-handed with the +axis normal.
        if (dir > 0)
          mesh.faces.push_back({corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)});
        else
          mesh.faces.push_back({corner(0, 0), corner(0, 1), corner(1, 1), corner(1, 0)});
      }
  }
  mesh.vertices.resize(static_cast<Eigen::Index>(pts.size()), 3);
  for (std::size_t i = 0; i < pts.size(); ++i) mesh.vertices.row(static_cast<Eigen::Index>(i)) = pts[i];
  return mesh;
}

inline PolygonMesh cubeMesh() { return voxelSurface({{0, 0, 0}}); }

/// 3 x 3 ring of voxels around a hole: genus 1.
inline PolygonMesh genus1Mesh() {
  std::vector<std::array<int, 3>> cells;
  for (int x = 0; x < 3; ++x)
    for (int y = 0; y < 3; ++y)
      if (!(x == 1 && y == 1)) cells.push_back({x, y, 0});
  return voxelSurface(cells);
}

/// 5 x 3 slab with two holes: genus 2.
inline PolygonMesh genus2Mesh() {
  std::vector<std::array<int, 3>> cells;
  for (int x = 0; x < 5; ++x)
    for (int y = 0; y < 3; ++y)
      if (!(y == 1 && (x == 1 || x == 3))) cells.push_back({x, y, 0});
  return voxelSurface(cells);
}

/// A tube of `sides` around the z axis, `rings` rings, closed by an n-gon cap at z = 0 and open at
/// the top: one boundary loop, like a truncated long bone.
inline PolygonMesh tubeMesh(int sides = 6, int rings = 3, double radius = 10, double height = 30) {
  PolygonMesh m;
  m.vertices.resize(sides * rings, 3);
  const double pi = 3.14159265358979323846;
  for (int r = 0; r < rings; ++r)
    for (int i = 0; i < sides; ++i) {
      const double a = 2 * pi * i / sides;
      m.vertices.row(r * sides + i) << radius * std::cos(a), radius * std::sin(a), height * r / (rings - 1);
    }
  std::vector<int> cap;
  for (int i = sides - 1; i >= 0; --i) cap.push_back(i);  // facing -z
  m.faces.push_back(cap);
  for (int r = 0; r + 1 < rings; ++r)
    for (int i = 0; i < sides; ++i) {
      const int j = (i + 1) % sides;
      m.faces.push_back({r * sides + i, r * sides + j, (r + 1) * sides + j, (r + 1) * sides + i});
    }
  return m;
}

inline PolygonMesh octahedronMesh(double s = 10) {
  PolygonMesh m;
  m.vertices.resize(6, 3);
  m.vertices << s, 0, 0, -s, 0, 0, 0, s, 0, 0, -s, 0, 0, 0, s, 0, 0, -s;
  m.faces = {{0, 2, 4}, {2, 1, 4}, {1, 3, 4}, {3, 0, 4}, {2, 0, 5}, {1, 2, 5}, {3, 1, 5}, {0, 3, 5}};
  return m;
}

inline Polyhedron poly(const PolygonMesh& m) { return Polyhedron::fromMesh(m, "test"); }

/// Uniformly random surface points.
inline std::vector<SurfacePoint> randomPoints(int nQuads, int count, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> q(0, nQuads - 1);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<SurfacePoint> pts(count);
  for (auto& p : pts) p = SurfacePoint{q(rng), u(rng), u(rng)};
  return pts;
}

}  // namespace carpus::test
