// SurfacePoint: the currency between layers. A point of a manifold surface is a quad of the manifold
// polyhedron and local coordinates (s, t) in the unit square of that quad; corner k of the quad
// (k-th vertex of the face) sits at (0,0), (1,0), (1,1), (0,1) for k = 0, 1, 2, 3.
#pragma once

#include <cmath>

namespace carpus {

struct SurfacePoint {
  int quad = -1;  ///< quad (face) index of the manifold polyhedron; -1 = invalid
  double s = 0;   ///< in [0, 1]
  double t = 0;   ///< in [0, 1]

  bool valid() const {
    return quad >= 0 && std::isfinite(s) && std::isfinite(t) && s >= 0 && s <= 1 && t >= 0 && t <= 1;
  }
};

}  // namespace carpus
