// carpus_python_reference: prints quantities of a surface computed with the C++ API, for the pytest
// suite to compare with the same quantities computed through the Python bindings.
//   carpus_python_reference GENERATOR LEVELS K RESOLUTION X Y Z QUAD S T
// Builds the surface of GENERATOR (a mesh file) with LEVELS and C^K, tessellates it with RESOLUTION,
// queries the closest point of (X, Y, Z) and evaluates the surface at (QUAD, S, T). Output: one
// "key value..." line each, reals with 17 significant digits.
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>

#include "carpus/surface/closest_point.h"
#include "carpus/surface/continuity.h"
#include "carpus/surface/manifold_surface.h"
#include "carpus/surface/tessellation.h"

int main(int argc, char** argv) {
  if (argc != 11) {
    std::fprintf(stderr, "usage: %s GENERATOR LEVELS K RESOLUTION X Y Z QUAD S T\n", argv[0]);
    return 2;
  }
  try {
    carpus::SurfaceOptions o;
    o.levels = std::atoi(argv[2]);
    o.k = std::atoi(argv[3]);
    const int resolution = std::atoi(argv[4]);
    const Eigen::Vector3d x(std::strtod(argv[5], nullptr), std::strtod(argv[6], nullptr), std::strtod(argv[7], nullptr));
    const carpus::SurfacePoint p{std::atoi(argv[8]), std::strtod(argv[9], nullptr), std::strtod(argv[10], nullptr)};

    const carpus::ManifoldSurface S = carpus::ManifoldSurface::fromGenerator(carpus::readPolyhedron(argv[1]), o);
    const carpus::Tessellation T = carpus::tessellate(S, resolution);
    std::printf("quads %d\n", S.nQuads());
    std::printf("charts %d\n", S.nCharts());
    std::printf("tessellation_vertices %d\n", T.mesh.nVertices());
    std::printf("tessellation_triangles %d\n", T.mesh.nFaces());
    std::printf("partition_of_unity_error %.17g\n", carpus::partitionOfUnityError(S, 1000, 1));

    const carpus::SurfaceQuery Q(S);
    const carpus::ClosestPoint c = Q.closestPoint(x);
    std::printf("closest_distance %.17g\n", c.distance);
    std::printf("closest_signed_distance %.17g\n", c.signedDistance);
    std::printf("closest_quad %d\n", c.foot.quad);
    std::printf("closest_position %.17g %.17g %.17g\n", c.position[0], c.position[1], c.position[2]);

    const Eigen::Vector3d y = S.position(p);
    const carpus::SurfaceGeometry g = S.geometry(p);
    std::printf("position %.17g %.17g %.17g\n", y[0], y[1], y[2]);
    std::printf("normal %.17g %.17g %.17g\n", g.normal[0], g.normal[1], g.normal[2]);
    std::printf("k1 %.17g\n", g.k1);
    std::printf("k2 %.17g\n", g.k2);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  return 0;
}
