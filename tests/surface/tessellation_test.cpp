#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <map>

#include "carpus/surface/polyhedron.h"
#include "carpus/surface/tessellation.h"
#include "surface/test_shapes.h"

using namespace carpus;
using namespace carpus::test;

TEST(Tessellation, WatertightWithSitesAndNormals) {
  struct Case {
    PolygonMesh mesh;
    int genus, loops;
  };
  for (const Case& c : {Case{genus2Mesh(), 2, 0}, Case{tubeMesh(), 0, 1}}) {
    const ManifoldSurface S = ManifoldSurface::fromGenerator(poly(c.mesh));
    for (int N : {1, 4}) {
      const Tessellation T = tessellate(S, N);
      EXPECT_EQ(T.mesh.nFaces(), 2 * N * N * S.nQuads());
      EXPECT_EQ(static_cast<int>(T.triangleQuad.size()), T.mesh.nFaces());
      // Watertight and same topology as the surface: the triangle mesh is a valid polyhedron.
      const Polyhedron P = Polyhedron::fromMesh(T.mesh, "tessellation");
      EXPECT_EQ(P.topology.genus(), c.genus);
      EXPECT_EQ(P.topology.nBoundaryLoops(), c.loops);
      for (int v = 0; v < T.mesh.nVertices(); ++v) {
        ASSERT_TRUE(T.sites[v].valid());
        EXPECT_LT((S.position(T.sites[v]) - T.mesh.vertices.row(v).transpose()).norm(), 1e-12);
        EXPECT_NEAR(T.mesh.normals.row(v).norm(), 1.0, 1e-12);
      }
      // Triangle normals agree with vertex normals (outward orientation).
      for (int f = 0; f < T.mesh.nFaces(); ++f) {
        const auto& t = T.mesh.faces[f];
        const Eigen::Vector3d a = T.mesh.vertices.row(t[0]), b = T.mesh.vertices.row(t[1]), d = T.mesh.vertices.row(t[2]);
        const Eigen::Vector3d n = (b - a).cross(d - a);
        EXPECT_GT(n.dot(T.mesh.normals.row(t[0]).transpose()), 0);
      }
    }
  }
}

TEST(Tessellation, EnclosedVolumeConvergesWithResolution) {
  // Volume of the closed tessellation converges (second order) as the resolution grows.
  const ManifoldSurface S = ManifoldSurface::fromGenerator(poly(cubeMesh()));
  auto volume = [&](int N) {
    const Tessellation T = tessellate(S, N);
    double v = 0;
    for (const auto& t : T.mesh.faces)
      v += T.mesh.vertices.row(t[0]).dot(T.mesh.vertices.row(t[1]).cross(T.mesh.vertices.row(t[2]))) / 6.0;
    return v;
  };
  const double v4 = volume(4), v8 = volume(8), v16 = volume(16);
  EXPECT_GT(v4, 0);
  const double ratio = std::abs(v8 - v4) / std::abs(v16 - v8);
  EXPECT_GT(ratio, 3.0);  // ~4 for second order
}
