// Tests of the point cloud readers and writers (surface/src/point_cloud_io.cpp).
#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "carpus/surface/error.h"
#include "carpus/surface/mesh_io.h"
#include "carpus/surface/point_cloud_io.h"
#include "test_util.h"

namespace fs = std::filesystem;

namespace {

/// A fresh folder per test (removed at the end).
struct CloudDir : carpus::test::TempDir {
  CloudDir() : carpus::test::TempDir("carpus_point_cloud_io_test") {}
};

std::string cloudError(const std::function<void()>& f) { return carpus::test::requiredErrorOf(f); }

std::string parseCloudError(const std::string& content, const std::string& name) {
  return cloudError([&] { carpus::parsePointCloudText(content, name); });
}

#define EXPECT_CONTAINS(text, part) EXPECT_NE(std::string(text).find(part), std::string::npos) << "message: " << (text)

Eigen::MatrixX3d rows(std::initializer_list<std::array<double, 3>> r) {
  Eigen::MatrixX3d m(static_cast<Eigen::Index>(r.size()), 3);
  Eigen::Index i = 0;
  for (const auto& p : r) m.row(i++) << p[0], p[1], p[2];
  return m;
}

}  // namespace

TEST(PointCloudIo, ReadsWhitespaceSeparatedXyzWithCommentsAndBlankLines) {
  CloudDir dir;
  const std::string path = dir.write("a.xyz", "# scanner output\n\n1 2 3\n  -4.5\t5e-1   6  # a comment\n\r\n7 8 9\r\n");
  const Eigen::MatrixX3d p = carpus::readPointCloud(path);
  EXPECT_TRUE(p == rows({{1, 2, 3}, {-4.5, 0.5, 6}, {7, 8, 9}})) << p;
  EXPECT_EQ(carpus::readPointCloudWithNormals(path).normals.rows(), 0);
}

TEST(PointCloudIo, ReadsCsvWithHeaderAndNormals) {
  CloudDir dir;
  const std::string path = dir.write("n.CSV", "X,Y,Z,NX,NY,NZ\n0.1, 0.2, 0.3, 0, 0, 1\n1,2,3,0.6,0.8,0\n");
  const carpus::PointCloud c = carpus::readPointCloudWithNormals(path);
  EXPECT_TRUE(c.points == rows({{0.1, 0.2, 0.3}, {1, 2, 3}}));
  EXPECT_TRUE(c.normals == rows({{0, 0, 1}, {0.6, 0.8, 0}}));
  EXPECT_TRUE(carpus::readPointCloud(dir.write("s.txt", "x;y;z\n1;2;3\n")) == rows({{1, 2, 3}}));
}

TEST(PointCloudIo, PtsCountLineAndUnitScale) {
  CloudDir dir;
  carpus::MeshReadOptions o;
  o.unitScale = 1000;
  const std::string path = dir.write("c.pts", "2\n0.001 0.002 0.003\n1 0 0\n");
  EXPECT_TRUE(carpus::readPointCloud(path, o) == rows({{1, 2, 3}, {1000, 0, 0}}));
  EXPECT_CONTAINS(parseCloudError("3\n1 2 3\n4 5 6\n", "c.pts"), "c.pts: the point count line says 3 points but the file has 2");
  EXPECT_EQ(carpus::parsePointCloudText("", "e.xyz").points.rows(), 0);
}

TEST(PointCloudIo, MeshFilesGiveTheirVertices) {
  CloudDir dir;
  const std::string off = dir.write("m.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0.5\n3 0 1 2\n");
  EXPECT_TRUE(carpus::readPointCloud(off) == rows({{0, 0, 0}, {1, 0, 0}, {0, 1, 0.5}}));
  carpus::PolygonMesh m;
  m.vertices = rows({{1, 2, 3}, {4, 5, 6}, {7, 8, 10}});
  m.normals = rows({{0, 0, 1}, {0, 1, 0}, {1, 0, 0}});
  m.faces = {{0, 1, 2}};
  carpus::writeMesh(dir.file("m.ply"), m);
  const carpus::PointCloud c = carpus::readPointCloudWithNormals(dir.file("m.ply"));
  EXPECT_TRUE(c.points == m.vertices);
  EXPECT_TRUE(c.normals == m.normals);
}

TEST(PointCloudIo, Errors) {
  EXPECT_CONTAINS(parseCloudError("x y z\n1 2 3\n4 five 6\n", "p.xyz"), "p.xyz: line 3: 'five' (column 2) is not a number");
  EXPECT_CONTAINS(parseCloudError("1 2 3\n4 5 6 7 8 9\n", "p.xyz"), "p.xyz: line 2: found 6 columns but the first point (line 1) has 3");
  EXPECT_CONTAINS(parseCloudError("# c\n1 2 3 4\n", "p.xyz"), "p.xyz: line 2: expected 3 columns (x y z) or 6 (x y z nx ny nz), found 4");
  EXPECT_CONTAINS(parseCloudError("1 2 3\n4 nan 6\n", "p.xyz"), "p.xyz: line 2: point 1 has a non-finite coordinate");
  EXPECT_CONTAINS(parseCloudError("1 2 3 0 0 1\n4 5 6 0 inf 1\n", "p.xyz"), "p.xyz: line 2: point 1 has a non-finite normal");
  EXPECT_CONTAINS(parseCloudError("1,2,3\n4,,6\n", "p.csv"), "p.csv: line 2: column 2 is empty");
  EXPECT_CONTAINS(parseCloudError("1 2 3\n2.5\n", "p.xyz"), "p.xyz: line 2: found 1 columns but the first point (line 1) has 3");
  EXPECT_CONTAINS(parseCloudError("x y z\nx y z\n", "p.xyz"), "p.xyz: line 2: 'x' (column 1) is not a number");
  EXPECT_CONTAINS(parseCloudError("-3\n", "p.pts"), "p.pts: line 1: a single value '-3' must be the point count");
  CloudDir dir;
  EXPECT_CONTAINS(cloudError([&] { carpus::readPointCloud(dir.file("none.xyz")); }), "none.xyz: cannot open file: No such file or directory");
  EXPECT_CONTAINS(cloudError([&] { carpus::readPointCloud(dir.write("a.las", "x")); }), "a.las: unknown point cloud file extension '.las'");
  EXPECT_CONTAINS(cloudError([&] { carpus::readPointCloud(dir.write("bad.stl", "abc")); }), "bad.stl: byte 3: file is too short");
}

TEST(PointCloudIo, WriteRoundTripsExactly) {
  CloudDir dir;
  const Eigen::MatrixX3d p = rows({{0.1, 1.0 / 3.0, -2e-300}, {1e15, -0.0, 2.0 / 7.0}, {5, 6, 7}});
  for (const std::string name : {"p.xyz", "p.txt", "p.csv"}) {
    carpus::writePointCloud(dir.file(name), p);
    EXPECT_TRUE(carpus::readPointCloud(dir.file(name)) == p) << name;
  }
  carpus::PointCloud c{p, rows({{0, 0, 1}, {0.6, 0.8, 0}, {1.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0}})};
  carpus::writePointCloud(dir.file("n.csv"), c);
  const carpus::PointCloud r = carpus::readPointCloudWithNormals(dir.file("n.csv"));
  EXPECT_TRUE(r.points == c.points);
  EXPECT_TRUE(r.normals == c.normals);
  std::ifstream in(dir.file("n.csv"));
  std::string header;
  std::getline(in, header);
  EXPECT_EQ(header, "x,y,z,nx,ny,nz");
  EXPECT_EQ(dir.count(), 4u);
}

TEST(PointCloudIo, WriteRejectsBadInputWithoutCreatingAFile) {
  CloudDir dir;
  Eigen::MatrixX3d p = rows({{1, 2, 3}, {4, 5, 6}});
  p(1, 2) = std::nan("");
  const std::string path = dir.file("bad.xyz");
  EXPECT_CONTAINS(cloudError([&] { carpus::writePointCloud(path, p); }), path + ": cannot write point cloud: point 1 has a non-finite coordinate");
  EXPECT_CONTAINS(cloudError([&] { carpus::writePointCloud(path, carpus::PointCloud{rows({{1, 2, 3}}), rows({{0, 0, 1}, {0, 1, 0}})}); }),
                  "cannot write point cloud: 2 normals for 1 points");
  EXPECT_CONTAINS(cloudError([&] { carpus::writePointCloud(dir.file("p.ply"), rows({{1, 2, 3}})); }),
                  "p.ply: cannot write point clouds with extension '.ply' (supported: .xyz .txt .csv)");
  const std::string missing = dir.file("no/dir/p.xyz");
  EXPECT_CONTAINS(cloudError([&] { carpus::writePointCloud(missing, rows({{1, 2, 3}})); }), missing + ": cannot create file for writing");
  EXPECT_EQ(dir.count(), 0u);
}
