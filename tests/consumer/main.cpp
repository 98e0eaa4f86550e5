// carpus_consumer [GENERATOR]: builds the surface of a 20 mm cube made in code (8 vertices, 6 quads),
// prints its partition-of-unity error and the smooth distance of a point, and a helical axis from the
// kinematics layer. With GENERATOR (the installed share/carpus/generators/cube.obj), also checks that
// the file gives the same surface. Exit status 0 only when every check holds.
#include <cmath>
#include <cstdio>
#include <exception>

#include "carpus/kinematics/helical_axis.h"
#include "carpus/surface/closest_point.h"
#include "carpus/surface/continuity.h"
#include "carpus/surface/manifold_surface.h"

int main(int argc, char** argv) {
  try {
    carpus::PolygonMesh cube;
    cube.vertices.resize(8, 3);
    cube.vertices << 0, 0, 0, 0, 0, 20, 0, 20, 20, 0, 20, 0, 20, 0, 0, 20, 20, 0, 20, 20, 20, 20, 0, 20;
    cube.faces = {{0, 1, 2, 3}, {4, 5, 6, 7}, {0, 4, 7, 1}, {3, 2, 6, 5}, {0, 3, 5, 4}, {1, 7, 6, 2}};
    const carpus::ManifoldSurface S =
        carpus::ManifoldSurface::fromGenerator(carpus::Polyhedron::fromMesh(cube, "cube"));
    const double pou = carpus::partitionOfUnityError(S, 1000, 1);
    const carpus::SurfaceQuery Q(S);
    const carpus::ClosestPoint c = Q.closestPoint(Eigen::Vector3d(30, 10, 10));
    std::printf("quads %d\n", S.nQuads());
    std::printf("partition_of_unity_error %.17g\n", pou);
    std::printf("closest_distance %.17g\n", c.distance);

    namespace kin = carpus::kinematics;
    const kin::RigidTransform screw = kin::screwMotion(Eigen::Vector3d(0, 0, 1), Eigen::Vector3d(5, 0, 0),
                                                       kin::degToRad(30), 2.0);
    const kin::HelicalAxis h = kin::helicalAxis(screw);
    std::printf("helical_axis_angle_degrees %.17g\n", h.angleDegrees());
    std::printf("helical_axis_translation %.17g\n", h.translation);

    bool ok = pou <= 1e-13 && c.status == carpus::Status::Success && std::abs(h.angleDegrees() - 30) < 1e-12 &&
              std::abs(h.translation - 2) < 1e-12;
    if (argc > 1) {
      const carpus::ManifoldSurface F = carpus::ManifoldSurface::fromGenerator(carpus::readPolyhedron(argv[1]));
      const bool same = F.controlPoints() == S.controlPoints();
      std::printf("installed_generator %s\n", same ? "same" : "different");
      ok = ok && same;
    }
    std::printf("%s\n", ok ? "consumer ok" : "consumer FAILED");
    return ok ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "carpus_consumer: %s\n", e.what());
    return 1;
  }
}
