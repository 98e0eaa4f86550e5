// Tessellation of a manifold surface: a uniform (s, t) grid of resolution N per quad, evaluated on
// the smooth surface, as a watertight triangle mesh (vertices on shared quad edges are shared).
// Every vertex keeps its surface point (quad, s, t) and its unit normal.
#pragma once

#include <vector>

#include "carpus/surface/manifold_surface.h"
#include "carpus/surface/mesh.h"

namespace carpus {

struct Tessellation {
  PolygonMesh mesh;                 ///< triangles, counter-clockwise (outward), with per-vertex normals
  std::vector<SurfacePoint> sites;  ///< surface point of each vertex
  std::vector<int> triangleQuad;    ///< quad of each triangle
  int resolution = 0;               ///< grid cells per quad side
};

/// Tessellates S with `resolution` >= 1 cells per quad side (2 N^2 triangles per quad).
Tessellation tessellate(const ManifoldSurface& S, int resolution);

}  // namespace carpus
