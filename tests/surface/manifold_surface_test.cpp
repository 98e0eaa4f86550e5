// Properties of the manifold surface: topology, refinement, partition of unity, derivatives,
// continuity across quad edges (in chart coordinates), closeness to the Catmull-Clark limit,
// and the linear weight rows the fit uses.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <map>
#include <random>
#include <tbb/parallel_for.h>

#include "carpus/surface/error.h"
#include "carpus/surface/manifold_surface.h"
#include "carpus/surface/subdivision.h"
#include "evaluation_isa.h"
#include "surface/test_shapes.h"

using namespace carpus;
using namespace carpus::test;
using ::testing::HasSubstr;

namespace {

struct Shape {
  const char* name;
  PolygonMesh mesh;
  int genus;
  int boundaryLoops;
};

std::vector<Shape> shapes() {
  return {{"cube", cubeMesh(), 0, 0},
          {"genus1", genus1Mesh(), 1, 0},
          {"genus2", genus2Mesh(), 2, 0},
          {"tube", tubeMesh(), 0, 1},
          {"octahedron", octahedronMesh(), 0, 0}};
}

double bboxDiagonal(const Eigen::MatrixX3d& V) {
  return (V.colwise().maxCoeff() - V.colwise().minCoeff()).norm();
}

std::string invalidInputMessage(const PolygonMesh& m) {
  try {
    Polyhedron::fromMesh(m, "generator.obj");
  } catch (const InvalidInput& e) {
    return e.what();
  }
  return "(no error)";
}

}  // namespace

TEST(Polyhedron, TopologyOfTestShapes) {
  for (const Shape& s : shapes()) {
    const Polyhedron P = poly(s.mesh);
    EXPECT_EQ(P.topology.genus(), s.genus) << s.name;
    EXPECT_EQ(P.topology.nBoundaryLoops(), s.boundaryLoops) << s.name;
    EXPECT_EQ(P.topology.nComponents(), 1) << s.name;
  }
}

TEST(Polyhedron, ValidationErrorsNameTheElement) {
  PolygonMesh m = cubeMesh();
  m.faces[3] = {m.faces[3][0], m.faces[3][1], m.faces[3][1], m.faces[3][2]};
  EXPECT_THAT(invalidInputMessage(m), HasSubstr("generator.obj: face 3 has a repeated vertex"));

  m = cubeMesh();
  m.faces[2] = {m.faces[2][0], m.faces[2][1]};
  EXPECT_THAT(invalidInputMessage(m), HasSubstr("face 2 has 2 vertices; faces need at least 3"));

  m = cubeMesh();
  std::reverse(m.faces[4].begin(), m.faces[4].end());
  EXPECT_THAT(invalidInputMessage(m), HasSubstr("inconsistent orientation"));

  m = cubeMesh();
  m.faces.push_back({m.faces[0][0], m.faces[0][1], static_cast<int>(m.vertices.rows())});
  m.vertices.conservativeResize(m.vertices.rows() + 1, 3);
  m.vertices.row(m.vertices.rows() - 1) << 5, 5, -7;
  EXPECT_THAT(invalidInputMessage(m), HasSubstr("is non-manifold: shared by faces"));

  m = cubeMesh();
  m.vertices(5, 1) = std::nan("");
  EXPECT_THAT(invalidInputMessage(m), HasSubstr("generator.obj: vertex 5 has a non-finite coordinate"));

  m = cubeMesh();
  m.vertices.conservativeResize(m.vertices.rows() + 1, 3);
  m.vertices.row(8) << 1, 2, 3;
  EXPECT_THAT(invalidInputMessage(m), HasSubstr("vertex 8 is used by no face (isolated)"));

  m = cubeMesh();
  m.faces[1][2] = 99;
  EXPECT_THAT(invalidInputMessage(m), HasSubstr("face 1 has vertex index 99 but there are 8 vertices"));

  m = cubeMesh();
  m.vertices.row(m.faces[0][1]) = m.vertices.row(m.faces[0][0]);
  EXPECT_THAT(invalidInputMessage(m), HasSubstr("is degenerate"));

  // Two cubes sharing one vertex only: a non-manifold vertex.
  PolygonMesh a = voxelSurface({{0, 0, 0}});
  PolygonMesh b = voxelSurface({{1, 1, 1}});
  int shared_a = -1, shared_b = -1;
  for (int i = 0; i < a.vertices.rows(); ++i)
    for (int j = 0; j < b.vertices.rows(); ++j)
      if (a.vertices.row(i) == b.vertices.row(j)) shared_a = i, shared_b = j;
  ASSERT_GE(shared_a, 0);
  PolygonMesh two2;
  two2.vertices.resize(a.vertices.rows() + b.vertices.rows() - 1, 3);
  std::vector<int> map(b.vertices.rows());
  int next = static_cast<int>(a.vertices.rows());
  for (int i = 0; i < a.vertices.rows(); ++i) two2.vertices.row(i) = a.vertices.row(i);
  for (int j = 0; j < b.vertices.rows(); ++j) {
    if (j == shared_b) {
      map[j] = shared_a;
    } else {
      map[j] = next;
      two2.vertices.row(next++) = b.vertices.row(j);
    }
  }
  two2.faces = a.faces;
  for (auto f : b.faces) {
    for (int& v : f) v = map[v];
    two2.faces.push_back(f);
  }
  EXPECT_THAT(invalidInputMessage(two2),
              HasSubstr("vertex " + std::to_string(shared_a) + " is non-manifold"));
}

TEST(Subdivision, RefinementIsAffineAndAllQuads) {
  for (const Shape& s : shapes()) {
    const Polyhedron P = poly(s.mesh);
    for (int L = 1; L <= 2; ++L) {
      const SubdivisionStep r = catmullClark(P.topology, L);
      EXPECT_TRUE(r.topology.isAllQuads()) << s.name;
      EXPECT_EQ(r.topology.genus(), s.genus) << s.name;
      EXPECT_EQ(r.topology.nBoundaryLoops(), s.boundaryLoops) << s.name;
      const Eigen::VectorXd rowSums = r.matrix * Eigen::VectorXd::Ones(P.topology.nVertices());
      EXPECT_LT((rowSums.array() - 1.0).abs().maxCoeff(), 1e-14) << s.name;
    }
  }
}

TEST(Subdivision, LimitStencilsMatchDeepRefinement) {
  // The limit position of a vertex equals the position of the same vertex after many more steps.
  const Polyhedron P = poly(genus1Mesh());
  const SubdivisionStep r1 = catmullClark(P.topology, 1);
  const Eigen::MatrixX3d V1 = r1.matrix * P.positions;
  const Eigen::MatrixX3d limit = limitStencils(r1.topology) * V1;
  const SubdivisionStep deep = catmullClark(r1.topology, 5);
  const Eigen::MatrixX3d Vd = deep.matrix * V1;
  // Vertex points keep their index through refinement.
  const double err = (Vd.topRows(V1.rows()) - limit).rowwise().norm().maxCoeff();
  EXPECT_LT(err, 4e-3 * bboxDiagonal(V1)) << err;
}

TEST(ManifoldSurface, PartitionOfUnityAtRandomPoints) {
  for (const Shape& s : shapes()) {
    for (int k : {1, 2, 3, kSmoothInfinity}) {
      SurfaceOptions o;
      o.k = k;
      const ManifoldSurface S = ManifoldSurface::fromGenerator(poly(s.mesh), o);
      double worst = 0, minSum = 1e300;
      for (const SurfacePoint& p : randomPoints(S.nQuads(), 2000, 7)) {
        double w[4];
        S.atlas().partitionOfUnity(p, w);
        double sum = 0;
        for (double x : w) {
          EXPECT_GE(x, 0.0);
          sum += x;
        }
        worst = std::max(worst, std::abs(sum - 1.0));
        // Raw blend sum stays away from zero.
        double raw = 0;
        for (int c = 0; c < 4; ++c) {
          const Complex wc = S.atlas().toChart(p, c);
          raw += S.atlas().blend().evaluate(std::abs(wc));
        }
        minSum = std::min(minSum, raw);
      }
      EXPECT_LE(worst, 1e-13) << s.name << " k=" << k;
      EXPECT_GT(minSum, 0.05) << s.name << " k=" << k;
    }
  }
}

TEST(ManifoldSurface, ChartMapsRoundTrip) {
  const ManifoldSurface S = ManifoldSurface::fromGenerator(poly(genus2Mesh()));
  for (const SurfacePoint& p : randomPoints(S.nQuads(), 2000, 3)) {
    const int k = ManifoldSurface::nearestCorner(p);
    const Complex w = S.atlas().toChart(p, k);
    const SurfacePoint back = S.atlas().fromChart(S.atlas().corner(p.quad, k).vertex, w);
    const Eigen::Vector3d a = S.position(p), b = S.position(back);
    EXPECT_LT((a - b).norm(), 1e-10);
  }
}

TEST(ManifoldSurface, AnalyticDerivativesMatchFiniteDifferences) {
  for (const Shape& s : shapes()) {
    const ManifoldSurface S = ManifoldSurface::fromGenerator(poly(s.mesh));
    const double h = 1e-5;
    for (SurfacePoint p : randomPoints(S.nQuads(), 200, 11)) {
      p.s = 0.05 + 0.9 * p.s;
      p.t = 0.05 + 0.9 * p.t;
      const SurfaceJet J = S.evaluate(p, 2);
      EXPECT_LT((J.position - S.position(p)).norm(), 1e-12);
      auto at = [&](double ds, double dt) { return S.evaluate({p.quad, p.s + ds, p.t + dt}, 1); };
      const SurfaceJet sp = at(h, 0), sm = at(-h, 0), tp = at(0, h), tm = at(0, -h);
      const double scale = 1 + J.du.norm() + J.dv.norm();
      EXPECT_LT((J.du - (sp.position - sm.position) / (2 * h)).norm(), 1e-6 * scale) << s.name;
      EXPECT_LT((J.dv - (tp.position - tm.position) / (2 * h)).norm(), 1e-6 * scale) << s.name;
      EXPECT_LT((J.duu - (sp.du - sm.du) / (2 * h)).norm(), 1e-4 * scale) << s.name;
      EXPECT_LT((J.duv - (tp.du - tm.du) / (2 * h)).norm(), 1e-4 * scale) << s.name;
      EXPECT_LT((J.dvv - (tp.dv - tm.dv) / (2 * h)).norm(), 1e-4 * scale) << s.name;
      // Chart coordinates of every corner are a regular parameterisation inside the quad.
      for (int c = 0; c < 4; ++c) {
        const SurfaceJet C = S.evaluateInChart(p, c, 2);
        EXPECT_LT((C.position - J.position).norm(), 1e-12);
        const Complex w = S.atlas().toChart(p, c);
        const int v = S.atlas().corner(p.quad, c).vertex;
        auto atw = [&](double dx, double dy) {
          return S.position(S.atlas().fromChart(v, w + Complex(dx, dy)));
        };
        if (std::abs(w) > 0.9) continue;  // finite differences would leave the chart
        if (S.atlas().chart(v).boundary && w.imag() < 2 * h) continue;
        const double hw = 1e-6;
        const Eigen::Vector3d fx = (atw(hw, 0) - atw(-hw, 0)) / (2 * hw);
        const Eigen::Vector3d fy = (atw(0, hw) - atw(0, -hw)) / (2 * hw);
        const double sc = 1 + C.du.norm() + C.dv.norm();
        EXPECT_LT((C.du - fx).norm(), 1e-5 * sc) << s.name << " corner " << c;
        EXPECT_LT((C.dv - fy).norm(), 1e-5 * sc) << s.name << " corner " << c;
      }
    }
  }
}

TEST(ManifoldSurface, ContinuityAcrossEveryQuadEdgeInChartCoordinates) {
  // At points on each quad edge, position and derivatives up to order 2 computed from either adjacent
  // quad, in the chart of an end vertex of the edge, agree.
  for (const Shape& s : shapes()) {
    const ManifoldSurface S = ManifoldSurface::fromGenerator(poly(s.mesh));
    const PolyhedronTopology& M = S.topology().manifold;
    double worst[3] = {0, 0, 0};
    for (int h = 0; h < M.nHalfedges(); ++h) {
      const int t = M.twin(h);
      if (t < 0 || t < h) continue;
      const int q1 = M.face(h), q2 = M.face(t);
      const int k1 = h - M.faceHalfedge(q1);  // corner of origin(h) in q1
      const int v = M.origin(h);
      const int k2 = (t - M.faceHalfedge(q2) + 1) % 4;  // origin(h) = target(t) in q2
      for (double f : {0.1, 0.3, 0.5, 0.7, 0.9}) {
        // Point at fraction f from v along the edge, in each quad's (s, t).
        auto along = [](int corner, double frac) {
          // Corner k's real edge runs to corner k+1.
          static const double P[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
          const int n = (corner + 1) % 4;
          return SurfacePoint{-1, P[corner][0] + frac * (P[n][0] - P[corner][0]),
                              P[corner][1] + frac * (P[n][1] - P[corner][1])};
        };
        SurfacePoint p1 = along(k1, f);
        p1.quad = q1;
        // In q2, v is corner k2 and the edge is v's imaginary edge, toward corner k2 - 1.
        static const double P[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
        const int o = (k2 + 3) % 4;
        SurfacePoint p2{q2, P[k2][0] + f * (P[o][0] - P[k2][0]), P[k2][1] + f * (P[o][1] - P[k2][1])};
        ASSERT_EQ(S.atlas().corner(q2, k2).vertex, v);
        ASSERT_LT(std::abs(S.atlas().toChart(p1, k1) - S.atlas().toChart(p2, k2)), 1e-12);
        const SurfaceJet a = S.evaluateInChart(p1, k1, 2);
        const SurfaceJet b = S.evaluateInChart(p2, k2, 2);
        const double scale = 1 + a.du.norm() + a.dv.norm();
        worst[0] = std::max(worst[0], (a.position - b.position).norm() / scale);
        worst[1] = std::max(worst[1], ((a.du - b.du).norm() + (a.dv - b.dv).norm()) / scale);
        worst[2] = std::max(worst[2],
                            ((a.duu - b.duu).norm() + (a.duv - b.duv).norm() + (a.dvv - b.dvv).norm()) / scale);
      }
    }
    std::printf("%s continuity jumps: %.3g %.3g %.3g\n", s.name, worst[0], worst[1], worst[2]);
    EXPECT_LT(worst[0], 1e-12) << s.name;
    EXPECT_LT(worst[1], 1e-9) << s.name;
    EXPECT_LT(worst[2], 1e-8) << s.name;
  }
}

TEST(ManifoldSurface, DefaultSurfaceIsCloseToCatmullClarkLimit) {
  for (const Shape& s : shapes()) {
    const ManifoldSurface S = ManifoldSurface::fromGenerator(poly(s.mesh));
    const LimitSamples ref = sampleLimitSurface(S.topology().manifold, 4);
    const Eigen::MatrixX3d limit = ref.weights * S.manifoldPositions();
    double worst = 0;
    for (std::size_t r = 0; r < ref.sites.size(); ++r)
      worst = std::max(worst, (S.position(ref.sites[r]) - limit.row(static_cast<Eigen::Index>(r)).transpose()).norm());
    const double diag = bboxDiagonal(S.manifoldPositions());
    std::printf("%s: default surface vs limit max error %.4g of the diagonal\n", s.name, worst / diag);
    EXPECT_LT(worst, 0.01 * diag) << s.name << ": " << worst / diag;
    RecordProperty(std::string(s.name) + "_limit_error_rel", std::to_string(worst / diag));
  }
}

// manifoldVertexWeights contracts each chart's control-point weights with its patch operator; the row
// must equal the plain composition (every control-point weight times its operator row, summed per
// manifold vertex) in its entries and its pattern (a vertex listed iff the operator has a non-zero
// on the weighted block), since the fit places rows into a precomputed block pattern.
TEST(ManifoldSurface, ManifoldVertexWeightsAreTheControlPointWeightsThroughThePatchOperators) {
  for (const Shape& s : shapes()) {
    const ManifoldSurface S = ManifoldSurface::fromGenerator(poly(s.mesh));
    const SurfaceTopology& T = S.topology();
    const int nc = T.nControlPerPatch();
    int rows = 0;
    for (const SurfacePoint& p : randomPoints(S.nQuads(), 200, 11)) {
      std::map<int, double> ref;
      for (const auto& [index, weight] : S.controlPointWeights(p)) {
        const int chart = index / nc, row = index % nc;
        const Eigen::MatrixXd& F = T.patchOperator[static_cast<std::size_t>(chart)];
        const auto& cols = T.patchColumns[static_cast<std::size_t>(chart)];
        for (std::size_t c = 0; c < cols.size(); ++c)
          if (F(row, static_cast<Eigen::Index>(c)) != 0.0) ref[cols[c]] += weight * F(row, static_cast<Eigen::Index>(c));
      }
      const SparseWeights got = S.manifoldVertexWeights(p);
      ASSERT_EQ(got.size(), ref.size()) << s.name << ": quad " << p.quad << " (" << p.s << ", " << p.t << ")";
      auto it = ref.begin();
      for (const auto& [index, weight] : got) {
        ASSERT_EQ(index, it->first) << s.name;
        EXPECT_NEAR(weight, it->second, 1e-14 * (1 + std::abs(it->second))) << s.name << ": vertex " << index;
        ++it;
      }
      ++rows;
    }
    EXPECT_EQ(rows, 200);
  }
}

TEST(ManifoldSurface, WeightRowsReproducePositions) {
  for (const Shape& s : shapes()) {
    const Polyhedron P = poly(s.mesh);
    const ManifoldSurface S = ManifoldSurface::fromGenerator(P);
    for (const SurfacePoint& p : randomPoints(S.nQuads(), 100, 5)) {
      const Eigen::Vector3d x = S.position(p);
      Eigen::Vector3d a = Eigen::Vector3d::Zero(), b = a, c = a;
      double sa = 0, sb = 0, sc = 0;
      for (auto [i, w] : S.controlPointWeights(p)) a += w * S.controlPoints().row(i).transpose(), sa += w;
      for (auto [i, w] : S.manifoldVertexWeights(p)) b += w * S.manifoldPositions().row(i).transpose(), sb += w;
      for (auto [i, w] : S.generatorVertexWeights(p)) c += w * P.positions.row(i).transpose(), sc += w;
      EXPECT_LT((a - x).norm(), 1e-10);
      EXPECT_LT((b - x).norm(), 1e-9);
      EXPECT_LT((c - x).norm(), 1e-9);
      EXPECT_NEAR(sa, 1.0, 1e-12);
      EXPECT_NEAR(sb, 1.0, 1e-9);
      EXPECT_NEAR(sc, 1.0, 1e-9);
    }
  }
}

TEST(ManifoldSurface, CurvatureOfNearSphere) {
  // A cube refined twice is sphere-like; principal curvatures must be positive with outward normals.
  SurfaceOptions o;
  o.levels = 2;
  const ManifoldSurface S = ManifoldSurface::fromGenerator(poly(cubeMesh()), o);
  Eigen::Vector3d centre = S.manifoldPositions().colwise().mean();
  for (const SurfacePoint& p : randomPoints(S.nQuads(), 200, 2)) {
    const SurfaceGeometry g = S.geometry(p);
    EXPECT_GT(g.normal.dot(g.position - centre), 0);
    EXPECT_GT(g.k2, 0);
    EXPECT_GE(g.k1, g.k2);
    EXPECT_NEAR(g.d1.dot(g.normal), 0, 1e-9);
  }
}

// Generators of one connectivity share one topology (buildSurfaceTopology keeps the last ones built):
// the second surface is the same as one built from scratch, positions and all, and other options or
// another connectivity give another topology.
TEST(ManifoldSurface, SameConnectivitySharesTheTopology) {
  PolygonMesh a = genus1Mesh(), b = genus1Mesh();
  for (int v = 0; v < b.nVertices(); ++v) b.vertices.row(v) *= 1.0 + 0.01 * (v % 5);  // other positions
  const ManifoldSurface Sa = ManifoldSurface::fromGenerator(poly(a));
  const ManifoldSurface Sb = ManifoldSurface::fromGenerator(poly(b));
  EXPECT_EQ(&Sa.topology(), &Sb.topology());
  setSurfaceTopologyCacheCapacity(0);
  const ManifoldSurface fresh = ManifoldSurface::fromGenerator(poly(b));
  setSurfaceTopologyCacheCapacity(kSurfaceTopologyCacheCapacity);
  EXPECT_NE(&fresh.topology(), &Sb.topology());
  double worst = 0;
  for (const SurfacePoint& p : randomPoints(Sb.nQuads(), 200, 7))
    worst = std::max(worst, (Sb.evaluate(p, 2).duv - fresh.evaluate(p, 2).duv).norm() +
                                (Sb.position(p) - fresh.position(p)).norm());
  EXPECT_EQ(worst, 0.0);
  EXPECT_GT((Sa.controlPoints() - Sb.controlPoints()).norm(), 0.01);  // positions were not shared
  SurfaceOptions two;
  two.levels = 2;
  EXPECT_NE(&ManifoldSurface::fromGenerator(poly(a), two).topology(), &Sa.topology());
  EXPECT_NE(&ManifoldSurface::fromGenerator(poly(genus2Mesh())).topology(), &Sa.topology());
  // The cache was emptied above, so the next build is a new one, shared again from then on.
  const ManifoldSurface Sc = ManifoldSurface::fromGenerator(poly(a));
  EXPECT_EQ(&ManifoldSurface::fromGenerator(poly(b)).topology(), &Sc.topology());
}

// Concurrent builds (from tasks of a parallel loop, whose own builds run parallel loops too), with the
// cache on and off: every surface equals the one built alone.
TEST(ManifoldSurface, ConcurrentTopologyBuildsAgree) {
  const std::vector<PolygonMesh> meshes = {genus1Mesh(), genus2Mesh(), cubeMesh()};
  std::vector<ManifoldSurface> alone;
  for (const PolygonMesh& m : meshes) alone.push_back(ManifoldSurface::fromGenerator(poly(m)));
  for (std::size_t capacity : {std::size_t(0), kSurfaceTopologyCacheCapacity}) {
    setSurfaceTopologyCacheCapacity(capacity);
    std::vector<double> worst(12, -1.0);
    tbb::parallel_for(0, 12, [&](int k) {
      const int which = k % 3;
      const ManifoldSurface S = ManifoldSurface::fromGenerator(poly(meshes[which]));
      worst[k] = (S.controlPoints() - alone[which].controlPoints()).cwiseAbs().maxCoeff();
    });
    for (int k = 0; k < 12; ++k) EXPECT_EQ(worst[k], 0.0) << "capacity " << capacity << ", task " << k;
  }
  setSurfaceTopologyCacheCapacity(kSurfaceTopologyCacheCapacity);
}

TEST(ManifoldSurface, RejectsBadOptions) {
  SurfaceOptions o;
  o.k = 3;
  o.degree = 3;
  try {
    ManifoldSurface::fromGenerator(poly(cubeMesh()), o);
    FAIL();
  } catch (const InvalidInput& e) {
    EXPECT_THAT(e.what(), HasSubstr("patch degree must be >= k + 1 = 4"));
  }
  o = SurfaceOptions{};
  o.levels = 0;
  EXPECT_THROW(ManifoldSurface::fromGenerator(poly(cubeMesh()), o), InvalidInput);
}

TEST(BlendFunction, ValuesDerivativesAndFlatEnds) {
  for (int k : {1, 2, 3, 4, 6, 9, kSmoothInfinity}) {
    const BlendFunction b(k, 0.4, 0.95);
    EXPECT_EQ(b.value(0.1), 1.0);
    EXPECT_EQ(b.value(0.97), 0.0);
    double prev = 1.0;
    for (int i = 1; i < 200; ++i) {
      const double r = 0.4 + 0.55 * i / 200.0;
      double d1, d2;
      const double v = b.evaluate(r, &d1, &d2);
      EXPECT_NEAR(b.value(r), v, 1e-14) << "k=" << k;
      EXPECT_LE(v, prev + 1e-15);  // monotone decreasing
      prev = v;
      const double h = 1e-6;
      EXPECT_NEAR(d1, (b.evaluate(r + h) - b.evaluate(r - h)) / (2 * h), 1e-6 * (1 + std::abs(d1)));
      double a1, c1;
      b.evaluate(r + h, &a1);
      b.evaluate(r - h, &c1);
      EXPECT_NEAR(d2, (a1 - c1) / (2 * h), 1e-4 * (1 + std::abs(d2))) << "k=" << k << " r=" << r;
    }
    // Symmetry of the smoothstep: b(r0 + x w) + b(r1 - x w) = 1.
    EXPECT_NEAR(b.value(0.4 + 0.3 * 0.55) + b.value(0.95 - 0.3 * 0.55), 1.0, 1e-14);
  }
}

TEST(ChartAtlas, TransitionMapsComposeToIdentity) {
  // For two corner charts u, v of a quad, the transition v -> u maps w_v(p) to w_u(p), and u -> v back.
  for (const PolygonMesh& m : {genus2Mesh(), tubeMesh(), octahedronMesh()}) {
    const ManifoldSurface S = ManifoldSurface::fromGenerator(poly(m));
    const ChartAtlas& A = S.atlas();
    int checked = 0;
    for (SurfacePoint p : randomPoints(S.nQuads(), 1000, 21)) {
      p.s = 0.02 + 0.96 * p.s;  // stay off the quad edges, where a point belongs to two quads
      p.t = 0.02 + 0.96 * p.t;
      for (int a = 0; a < 4; ++a)
        for (int b = 0; b < 4; ++b) {
          if (a == b) continue;
          const int va = A.corner(p.quad, a).vertex, vb = A.corner(p.quad, b).vertex;
          const Complex wa = A.toChart(p, a), wb = A.toChart(p, b);
          if (absFast(wa) >= 0.999 || absFast(wb) >= 0.999) continue;  // outside one of the charts
          Complex t1, t2;
          ASSERT_TRUE(A.transition(va, wa, vb, &t1));
          EXPECT_LT(absFast(t1 - wb), 1e-12);
          ASSERT_TRUE(A.transition(vb, t1, va, &t2));
          EXPECT_LT(absFast(t2 - wa), 1e-12);
          ++checked;
        }
    }
    EXPECT_GT(checked, 1000);
  }
}

// The AVX2 build of the evaluation and of position() (chosen by the CPU, manifold_surface.cpp) uses no FMA, so each sum
// and product rounds as in the baseline build: both give the same bits for every shape, order and base
// chart, for cubic and general-degree patches and the C^inf blend (random control points, so that no
// symmetry hides a difference).
TEST(ManifoldSurface, Avx2EvaluationGivesTheBaselineBits) {
  if (!detail::avx2EvaluationSupported()) GTEST_SKIP() << "this CPU (or build) has no AVX2 evaluation";
  std::mt19937 rng(25);
  std::normal_distribution<double> g(0, 0.3);
  long compared = 0, differing = 0;
  // Every shape with the defaults (C^2, cubic patches), and the genus-1 one as C^3 (quartic patches:
  // the evaluation's general-degree path) and C^inf (the smooth blend).
  std::vector<std::pair<PolygonMesh, SurfaceOptions>> cases;
  for (const Shape& sh : shapes()) cases.push_back({sh.mesh, SurfaceOptions{}});
  SurfaceOptions c3, cinf;
  c3.k = 3;
  cinf.k = kSmoothInfinity;
  cases.push_back({genus1Mesh(), c3});
  cases.push_back({genus1Mesh(), cinf});
  for (auto& [mesh, o] : cases) {
    o.levels = 2;
    ManifoldSurface S = ManifoldSurface::fromGenerator(poly(mesh), o);
    ControlPoints G = S.controlPoints();
    for (Eigen::Index i = 0; i < G.rows(); ++i)
      for (int c = 0; c < 3; ++c) G(i, c) += g(rng);
    S.setControlPoints(G);
    const std::vector<SurfacePoint> pts = randomPoints(S.nQuads(), 4000, 26);
    auto jets = [&](bool avx2) {
      EXPECT_EQ(detail::useAvx2Evaluation(avx2), avx2);
      std::vector<SurfaceJet> out;
      for (const SurfacePoint& p : pts) {
        for (int order = 0; order <= 2; ++order) {
          out.push_back(S.evaluate(p, order));
          for (int k = 0; k < 4; ++k) out.push_back(S.evaluateInChart(p, k, order));
        }
        SurfaceJet onlyPosition;  // position(), built twice as well
        onlyPosition.position = S.position(p);
        out.push_back(onlyPosition);
      }
      return out;
    };
    const std::vector<SurfaceJet> base = jets(false), wide = jets(true);
    ASSERT_EQ(base.size(), wide.size());
    for (std::size_t i = 0; i < base.size(); ++i) {
      const SurfaceJet &a = base[i], &b = wide[i];
      const Eigen::Vector3d* va[6] = {&a.position, &a.du, &a.dv, &a.duu, &a.duv, &a.dvv};
      const Eigen::Vector3d* vb[6] = {&b.position, &b.du, &b.dv, &b.duu, &b.duv, &b.dvv};
      for (int k = 0; k < 6; ++k)
        for (int c = 0; c < 3; ++c) {
          ++compared;
          // Bits, not values: -0 against +0 or two NaNs would count as well.
          differing += std::memcmp(&(*va[k])[c], &(*vb[k])[c], sizeof(double)) != 0;
        }
    }
  }
  detail::useAvx2Evaluation(true);
  EXPECT_GT(compared, 1000000);
  EXPECT_EQ(differing, 0) << "of " << compared << " coordinates";
}
