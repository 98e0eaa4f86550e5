// Continuity of every order up to k across all quad edges (extraordinary vertices included),
// measured with Taylor jets in chart coordinates, and the jets against the analytic evaluator.
#include <gtest/gtest.h>

#include "carpus/surface/continuity.h"
#include "surface/test_shapes.h"

using namespace carpus;
using namespace carpus::test;

TEST(Continuity, JetDerivativesMatchAnalyticEvaluator) {
  const ManifoldSurface S = ManifoldSurface::fromGenerator(poly(genus2Mesh()));
  for (const SurfacePoint& p : randomPoints(S.nQuads(), 50, 9)) {
    for (int c = 0; c < 4; ++c) {
      const SurfaceJet J = S.evaluateInChart(p, c, 2);
      const auto D = chartDerivatives(S, p, c, 2);
      EXPECT_LT((D[0] - J.position).norm(), 1e-12);
      EXPECT_LT((D[1] - J.du).norm(), 1e-9 * (1 + J.du.norm()));
      EXPECT_LT((D[2] - J.dv).norm(), 1e-9 * (1 + J.dv.norm()));
      EXPECT_LT((D[3] - J.duu).norm(), 1e-8 * (1 + J.duu.norm()));
      EXPECT_LT((D[4] - J.duv).norm(), 1e-8 * (1 + J.duv.norm()));
      EXPECT_LT((D[5] - J.dvv).norm(), 1e-8 * (1 + J.dvv.norm()));
    }
  }
}

TEST(Continuity, AllDerivativesUpToKAgreeAcrossEdges) {
  struct Case {
    const char* name;
    PolygonMesh mesh;
  };
  const std::vector<Case> cases = {{"cube", cubeMesh()}, {"genus1", genus1Mesh()}, {"genus2", genus2Mesh()},
                                   {"tube", tubeMesh()}, {"octahedron", octahedronMesh()}};
  for (const Case& c : cases) {
    for (int k : {1, 2, 3, 4, kSmoothInfinity}) {
      SurfaceOptions o;
      o.k = k;
      const ManifoldSurface S = ManifoldSurface::fromGenerator(poly(c.mesh), o);
      const int maxOrder = (k == kSmoothInfinity) ? 5 : k;
      const ContinuityReport r = measureContinuity(S, maxOrder, 3);
      ASSERT_EQ(static_cast<int>(r.jumps.size()), maxOrder + 1);
      EXPECT_GT(r.edgePoints, 0);
      for (int j = 0; j <= maxOrder; ++j)
        EXPECT_LT(r.jumps[j], 1e-8) << c.name << " k=" << k << " order " << j;
    }
  }
}

TEST(Continuity, NarrowBlendBandStaysSmooth) {
  // A narrow blend band (r0 close to r1) gives large blend derivatives; the surface must stay C^k
  // and a partition of unity.
  SurfaceOptions o;
  o.blendInner = 0.85;
  o.blendOuter = 0.95;
  const ManifoldSurface S = ManifoldSurface::fromGenerator(poly(genus1Mesh()), o);
  const ContinuityReport r = measureContinuity(S, 2, 3);
  for (double j : r.jumps) EXPECT_LT(j, 1e-8);
  EXPECT_LE(partitionOfUnityError(S, 1000), 1e-13);
}
