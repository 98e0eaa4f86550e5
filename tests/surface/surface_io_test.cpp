#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "carpus/surface/error.h"
#include "carpus/surface/surface_io.h"
#include "surface/test_shapes.h"

using namespace carpus;
using namespace carpus::test;
using ::testing::HasSubstr;

namespace {
std::string parseError(const std::string& text) {
  try {
    parseSurface(text, "bone.surface");
  } catch (const InvalidInput& e) {
    return e.what();
  }
  return "(no error)";
}
}  // namespace

TEST(SurfaceIo, RoundTripIsBitExact) {
  for (int k : {2, kSmoothInfinity}) {
    SurfaceOptions o;
    o.k = k;
    ManifoldSurface S = ManifoldSurface::fromGenerator(poly(tubeMesh()), o);
    // Free control points (as after fit level 3) must survive too.
    ControlPoints G = S.controlPoints();
    G(3, 1) += 0.123456789;
    S.setControlPoints(G);
    const auto dir = std::filesystem::temp_directory_path();
    const std::string path = (dir / "carpus_roundtrip.surface").string();
    writeSurface(path, S);
    const ManifoldSurface R = readSurface(path);
    EXPECT_EQ(R.options().k, k);
    EXPECT_EQ(R.options().grid, S.options().grid);
    EXPECT_TRUE((R.controlPoints().array() == S.controlPoints().array()).all());
    EXPECT_TRUE((R.manifoldPositions().array() == S.manifoldPositions().array()).all());
    EXPECT_TRUE((R.generatorPositions().array() == S.generatorPositions().array()).all());
    for (const SurfacePoint& p : randomPoints(S.nQuads(), 50, 1))
      EXPECT_EQ((R.position(p) - S.position(p)).norm(), 0.0);
    std::filesystem::remove(path);
  }
}

TEST(SurfaceIo, RejectsBadFiles) {
  const ManifoldSurface S = ManifoldSurface::fromGenerator(poly(cubeMesh()));
  const std::string good = formatSurface(S);
  EXPECT_THAT(parseError(""), HasSubstr("bone.surface: file ends after line 0 (truncated)"));
  EXPECT_THAT(parseError("hello 1\n"), HasSubstr("line 1: not a carpus surface file"));
  EXPECT_THAT(parseError("carpus-surface 7\n"), HasSubstr("unsupported surface file version 7"));
  // Truncated in the middle of the control points.
  const std::string cut = good.substr(0, good.rfind('\n', good.size() * 9 / 10) + 1);
  EXPECT_THAT(parseError(cut), HasSubstr("(truncated); expected control point"));
  // Inconsistent control point count.
  std::string bad = good;
  const auto pos = bad.find("control_points ");
  const auto eol = bad.find('\n', pos);
  bad.replace(pos, eol - pos, "control_points 7");
  EXPECT_THAT(parseError(bad), HasSubstr("control_points 7 is inconsistent"));
  // Garbled number.
  bad = good;
  const auto gv = bad.find("generator_vertices");
  const auto line2 = bad.find('\n', gv) + 1;
  bad.replace(line2, 3, "zzz");
  EXPECT_THAT(parseError(bad), HasSubstr("is not a number"));
  // A huge count is rejected before allocating.
  bad = good;
  const auto mv = bad.find("manifold_vertices ");
  bad.replace(mv, bad.find('\n', mv) - mv, "manifold_vertices 99999999");
  EXPECT_THAT(parseError(bad), HasSubstr("is inconsistent"));
  EXPECT_THAT(parseError("carpus-surface 1\nlevels 1\nk 2\ndegree 3\ngrid 5\nblend 0.4 0.95\nlimit_depth 3\n"
                         "smoothing 0\ngenerator_vertices 9000000\n0 0 0\n"),
              HasSubstr("announces 9000000 generator vertex rows but the file has only"));
  // Bad generator topology inside the file names the file.
  bad = good;
  const auto gf = bad.find("generator_faces");
  const auto fl = bad.find('\n', gf) + 1;
  bad.replace(fl, bad.find('\n', fl) - fl, "4 0 0 1 2");
  EXPECT_THAT(parseError(bad), HasSubstr("has a repeated vertex 0"));
  try {
    readSurface("/nonexistent/dir/x.surface");
    FAIL();
  } catch (const InvalidInput& e) {
    EXPECT_THAT(e.what(), HasSubstr("/nonexistent/dir/x.surface: cannot open file"));
  }
}
