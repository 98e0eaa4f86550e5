// Tests of the mesh readers and writers (surface/src/mesh_io*.cpp) and of AtomicFile.
// Small files of every format and encoding are written by the tests into a temporary folder.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "carpus/surface/atomic_file.h"
#include "carpus/surface/error.h"
#include "carpus/surface/mesh_io.h"
#include "test_util.h"

#ifdef CARPUS_HAVE_OPENMESH  // OpenMesh 9 as an independent reader of OBJ, OFF, PLY and STL
#include <OpenMesh/Core/IO/MeshIO.hh>
#include <OpenMesh/Core/Mesh/PolyMesh_ArrayKernelT.hh>
#endif

namespace fs = std::filesystem;
using carpus::PolygonMesh;

/// The InvalidInput message of f (a test failure when nothing is thrown).
template <typename F>
std::string errorOf(F&& f) {
  return carpus::test::requiredErrorOf(std::forward<F>(f));
}

/// A fresh folder per test (removed at the end).
struct TempDir : carpus::test::TempDir {
  TempDir() : carpus::test::TempDir("carpus_mesh_io_test") {}
};

namespace {



#define EXPECT_HAS(text, part) EXPECT_NE(std::string(text).find(part), std::string::npos) << "message: " << (text)

std::string readError(const std::string& path) {
  return errorOf([&] { carpus::readMesh(path); });
}
std::string parseError(const std::string& content, const std::string& name) {
  return errorOf([&] { carpus::parseMesh(content, name); });
}

/// Binary file builder.
struct Bytes {
  std::string s;
  Bytes& str(const std::string& t) {
    s += t;
    return *this;
  }
  template <typename T>
  Bytes& le(T v) {
    char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    s.append(b, sizeof(T));
    return *this;
  }
  template <typename T>
  Bytes& be(T v) {
    char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    std::reverse(b, b + sizeof(T));
    s.append(b, sizeof(T));
    return *this;
  }
};

void expectVertex(const PolygonMesh& m, int i, double x, double y, double z) {
  ASSERT_LT(i, m.nVertices());
  EXPECT_EQ(m.vertices(i, 0), x) << "vertex " << i;
  EXPECT_EQ(m.vertices(i, 1), y) << "vertex " << i;
  EXPECT_EQ(m.vertices(i, 2), z) << "vertex " << i;
}

using Faces = std::vector<std::vector<int>>;

// The unit square pyramid used by several format tests: 5 vertices, a quad base and 4 triangles.
const double kPyr[5][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {0.5, 0.5, 1}};
const Faces kPyrFaces = {{0, 3, 2, 1}, {0, 1, 4}, {1, 2, 4}, {2, 3, 4}, {3, 0, 4}};

void expectPyramid(const PolygonMesh& m) {
  ASSERT_EQ(m.nVertices(), 5);
  for (int i = 0; i < 5; ++i) expectVertex(m, i, kPyr[i][0], kPyr[i][1], kPyr[i][2]);
  EXPECT_EQ(m.faces, kPyrFaces);
}

/// A mesh with values that float cannot hold exactly, normals, two scalars and a quad.
PolygonMesh testMesh() {
  PolygonMesh m;
  m.vertices.resize(5, 3);
  m.vertices << 0.1, 0.2, 0.3, 1.0 / 3.0, -2.5e-7, 7.0, 1e10, 1.0 / 7.0, -0.0, -5.5, 4.25, 2.0 / 3.0, 3.14159, 2.71828, 1.41421;
  m.faces = {{0, 1, 2, 3}, {0, 3, 4}, {1, 4, 2}};
  m.normals.resize(5, 3);
  for (int i = 0; i < 5; ++i) m.normals.row(i) = m.vertices.row(i).normalized();
  m.normals.row(2) << 0.6, 0.0, 0.8;
  m.scalars.push_back({"distance_mm", Eigen::VectorXd::LinSpaced(5, -1.0 / 3.0, 2.0 / 3.0)});
  m.scalars.push_back({"curvature mean", (Eigen::VectorXd(5) << 1e-300, 0.5, -7.0 / 9.0, 12345.678, 0).finished()});
  return m;
}

}  // namespace

// ================================================================================================
// OBJ

TEST(MeshIoObj, ReadsEveryFaceIndexForm) {
  TempDir dir;
  const std::string path = dir.write("a.obj",
                                     "# a comment line\n"
                                     "mtllib x.mtl\no thing\n"
                                     "v 0 0 0\nv 1 0 0 # trailing comment\nv 1 1 0\nv 0 1 0\n"
                                     "v 0.5 0.5 1 1.0\n"  // optional w ignored
                                     "vt 0 0\nvt 1 0\nvn 0 0 1\n"
                                     "g group\ns 1\nusemtl m\n"
                                     "f 1 4 3 2\n"
                                     "f 1/1 2/2 5/1\n"
                                     "f 2/1/1 3/2/1 5/1/1\n"
                                     "f 3//1 4//1 5//1\n"
                                     "f -2 -5 -1\n"  // = 4 1 5
                                     "l 1 2\n");
  const PolygonMesh m = carpus::readMesh(path);
  expectPyramid(m);
  EXPECT_EQ(m.normals.rows(), 0);  // not every corner has a normal
}

TEST(MeshIoObj, PerVertexNormalsFromVn) {
  TempDir dir;
  const std::string path = dir.write("n.obj",
                                     "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvn 0 0.6 0.8\n"
                                     "f 1//1 2//1 3//2\n");
  const PolygonMesh m = carpus::readMesh(path);
  ASSERT_EQ(m.normals.rows(), 3);
  EXPECT_EQ(m.normals(0, 2), 1.0);
  EXPECT_EQ(m.normals(2, 1), 0.6);
  EXPECT_EQ(m.normals(2, 2), 0.8);
  carpus::MeshReadOptions noData;
  noData.readVertexData = false;
  EXPECT_EQ(carpus::readMesh(path, noData).normals.rows(), 0);
}

TEST(MeshIoObj, Errors) {
  const std::string v = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 1\n";
  EXPECT_HAS(parseError(v + "f 1 2 3\nf 1 2 9\n", "b.obj"), "b.obj: line 6: face 1 has vertex index 9 but the file has 4 vertices");
  EXPECT_HAS(parseError(v + "f 0 1 2\n", "b.obj"), "b.obj: line 5: face 0 has vertex index 0 (OBJ indices start at 1)");
  EXPECT_HAS(parseError(v + "f -1 -2 -7\n", "b.obj"), "line 5: face 0 has relative vertex index -7 but only 4 vertices precede it");
  EXPECT_HAS(parseError(v + "f 1 2\n", "b.obj"), "line 5: face 0 has 2 vertices (at least 3 needed)");
  EXPECT_HAS(parseError("v 0 0 0\nv 1 nan 0\n", "b.obj"), "b.obj: line 2: vertex 1 has a non-finite coordinate");
  EXPECT_HAS(parseError("v 0 0 0\nv 1 1e999 0\n", "b.obj"), "line 2: vertex 1 has a non-finite coordinate");
  EXPECT_HAS(parseError("v 0 0 zero\n", "b.obj"), "b.obj: line 1: 'zero' is not a number");
  EXPECT_HAS(parseError("v 0 0\n", "b.obj"), "line 1: vertex needs 3 coordinates (x y z), found 2");
  EXPECT_HAS(parseError(v + "f 1 2 x\n", "b.obj"), "line 5: face 0: 'x' is not a vertex index");
}

// ================================================================================================
// OFF

TEST(MeshIoOff, ReadsCommentsAndPolygons) {
  TempDir dir;
  const std::string path = dir.write("p.off",
                                     "OFF # the header\n"
                                     "# a comment\n\n"
                                     "5 5 8\n"
                                     "0 0 0\n1 0 0\n1 1 0  # comment after a vertex\n0 1 0\n0.5 0.5 1\n"
                                     "4 0 3 2 1\n3 0 1 4\n3 1 2 4 255 0 0\n3 2 3 4\n3 3 0 4\n");
  expectPyramid(carpus::readMesh(path));
  // counts on the header line, COFF colours ignored, CRLF line ends
  const PolygonMesh c = carpus::parseMesh(
      "COFF 3 1 0\r\n0 0 0 255 0 0 255\r\n2 0 0 0 255 0 255\r\n0 3 0 0 0 255 255\r\n3 0 1 2\r\n", "c.OFF");
  ASSERT_EQ(c.nVertices(), 3);
  expectVertex(c, 1, 2, 0, 0);
  expectVertex(c, 2, 0, 3, 0);
  EXPECT_EQ(c.faces, (Faces{{0, 1, 2}}));
  const PolygonMesh n = carpus::parseMesh("NOFF\n3 1 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0.6 0.8\n3 0 1 2\n", "n.off");
  ASSERT_EQ(n.normals.rows(), 3);
  EXPECT_EQ(n.normals(2, 1), 0.6);
}

TEST(MeshIoOff, Errors) {
  const std::string head = "OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 1\n";
  EXPECT_HAS(parseError(head + "3 0 1 2\n3 0 1 4\n", "q.off"), "q.off: line 8: face 1 has vertex index 4 but the file has 4 vertices");
  EXPECT_HAS(parseError(head + "3 0 1 2\n3 0 -1 2\n", "q.off"), "q.off: line 8: face 1 has negative vertex index -1");
  EXPECT_HAS(parseError(head + "3 0 1 2\n2 0 1\n", "q.off"), "line 8: face 1 has 2 vertices (at least 3 needed)");
  EXPECT_HAS(parseError(head + "3 0 1 2\n4 0 1 2\n", "q.off"), "line 8: face 1 declares 4 vertices but the line has 3 indices");
  EXPECT_HAS(parseError("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n", "q.off"), "q.off: line 5: file ends after 3 of 4 vertices");
  EXPECT_HAS(parseError(head + "3 0 1 2\n", "q.off"), "file ends after 1 of 2 faces");
  EXPECT_HAS(parseError("OFF\n1000000000 2000000000 0\n0 0 0\n", "q.off"),
             "q.off: line 2: header says 1000000000 vertices and 2000000000 faces but only 6 bytes follow");
  EXPECT_HAS(parseError("OFF\n3 1 0\n0 0 0\n1 inf 0\n0 1 0\n3 0 1 2\n", "q.off"), "q.off: line 4: vertex 1 has a non-finite coordinate");
  EXPECT_HAS(parseError("OFX\n3 1 0\n", "q.off"), "q.off: line 1: expected the header keyword OFF, found 'OFX'");
  EXPECT_HAS(parseError("OFF\n3 -1 0\n", "q.off"), "line 2: negative vertex or face count");
  EXPECT_HAS(parseError("OFF BINARY\n", "q.off"), "binary OFF is not supported");
  EXPECT_HAS(parseError("", "q.off"), "q.off: empty file");
}

// ================================================================================================
// PLY

namespace {

/// The pyramid as PLY: properties z, x, y (float or double) plus a uchar property and an extra
/// element before the faces; face lists with the given count/index types.
std::string plyPyramid(const std::string& format, bool useDouble, const std::string& countType,
                       const std::string& indexType, bool extras = true) {
  std::string h = "ply\nformat " + format + " 1.0\ncomment made by a test\n";
  if (extras) h += "obj_info nothing\n";
  const std::string ft = useDouble ? "double" : "float";
  h += "element vertex 5\nproperty " + ft + " z\nproperty uchar red\nproperty " + ft + " x\nproperty " + ft + " y\n";
  if (extras) h += "element edge 2\nproperty int vertex1\nproperty list uchar int loop\n";
  h += "element face 5\n";
  if (extras) h += "property uchar flags\n";
  h += "property list " + countType + " " + indexType + " vertex_indices\n";
  h += "end_header\n";
  Bytes b;
  b.str(h);
  const bool ascii = format == "ascii";
  const bool be = format == "binary_big_endian";
  auto num = [&](double v, const std::string& type) {
    if (ascii) {
      std::ostringstream os;
      os.precision(17);
      os << v << ' ';
      b.str(os.str());
      return;
    }
    auto put = [&](auto x) { be ? b.be(x) : b.le(x); };
    if (type == "float") put(static_cast<float>(v));
    else if (type == "double") put(v);
    else if (type == "uchar") put(static_cast<std::uint8_t>(v));
    else if (type == "ushort") put(static_cast<std::uint16_t>(v));
    else if (type == "int") put(static_cast<std::int32_t>(v));
    else if (type == "uint") put(static_cast<std::uint32_t>(v));
    else ADD_FAILURE() << type;
  };
  for (int i = 0; i < 5; ++i) {
    num(kPyr[i][2], ft);
    num(200, "uchar");
    num(kPyr[i][0], ft);
    num(kPyr[i][1], ft);
    if (ascii) b.str("\n");
  }
  for (int e = 0; e < 2 && extras; ++e) {
    num(e, "int");
    num(2, "uchar");
    num(0, "int");
    num(1, "int");
    if (ascii) b.str("\n");
  }
  for (const auto& f : kPyrFaces) {
    if (extras) num(7, "uchar");
    num(static_cast<double>(f.size()), countType);
    for (int v : f) num(v, indexType);
    if (ascii) b.str("\n");
  }
  return b.s;
}

}  // namespace

TEST(MeshIoPly, ReadsAsciiAndBothBinaryEncodings) {
  TempDir dir;
  for (const std::string format : {"ascii", "binary_little_endian", "binary_big_endian"})
    for (bool useDouble : {false, true})
      for (const auto& [ct, it] : std::vector<std::pair<std::string, std::string>>{{"uchar", "int"}, {"int", "uint"}, {"ushort", "int"}}) {
        SCOPED_TRACE(format + (useDouble ? " double " : " float ") + ct + " " + it);
        const std::string path = dir.write("p.ply", plyPyramid(format, useDouble, ct, it));
        const PolygonMesh m = carpus::readMesh(path);
        expectPyramid(m);
        EXPECT_EQ(m.normals.rows(), 0);
        EXPECT_TRUE(m.scalars.empty());  // uchar 'red' is not a scalar array
      }
}

TEST(MeshIoPly, ReadsNormalsAndFloatPropertiesAsScalars) {
  const std::string ply =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
      "property float nx\nproperty float ny\nproperty float nz\nproperty double quality\nproperty int label\n"
      "element face 1\nproperty list uchar int vertex_index\nend_header\n"
      "0 0 0 0 0 1 0.25 1\n1 0 0 0 0 1 -3 2\n0 1 0 0 0.5 0.75 1e-3 3\n3 0 1 2\n";
  const PolygonMesh m = carpus::parseMesh(ply, "s.ply");
  ASSERT_EQ(m.normals.rows(), 3);
  EXPECT_EQ(m.normals(2, 1), 0.5);
  EXPECT_EQ(m.normals(2, 2), 0.75);
  ASSERT_EQ(m.scalars.size(), 1u);
  EXPECT_EQ(m.scalars[0].name, "quality");
  EXPECT_EQ(m.scalars[0].values(1), -3.0);
  EXPECT_EQ(m.scalars[0].values(2), 1e-3);
  EXPECT_EQ(m.faces, (Faces{{0, 1, 2}}));
}

TEST(MeshIoPly, Errors) {
  const std::string h3 =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
      "element face 2\nproperty list uchar int vertex_indices\nend_header\n";  // header: 9 lines
  const std::string v3 = "0 0 0\n1 0 0\n0 1 0\n";                              // lines 10-12
  EXPECT_HAS(parseError(h3 + v3 + "3 0 1 2\n3 0 1 812\n", "bone.ply"),
             "bone.ply: line 14: face 1 has vertex index 812 but the file has 3 vertices");
  EXPECT_HAS(parseError(h3 + v3 + "3 0 1 2\n3 0 -1 2\n", "bone.ply"), "bone.ply: line 14: face 1 has negative vertex index -1");
  EXPECT_HAS(parseError(h3 + v3 + "3 0 1 2\n2 0 1\n", "bone.ply"), "line 14: face 1 has 2 vertices (at least 3 needed)");
  EXPECT_HAS(parseError(h3 + "0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n3 0 1 2\n", "bone.ply"),
             "bone.ply: line 11: vertex 1 has a non-finite coordinate");
  EXPECT_HAS(parseError(h3 + v3 + "3 0 1 2\n3 0 1\n", "bone.ply"), "file ends inside element 'face' (face 1 of 2)");
  EXPECT_HAS(parseError(h3 + "0 0 0\n1 zero 0\n", "bone.ply"), "bone.ply: line 11: 'zero' is not a number (in element 'vertex' (vertex 1 of 3))");
  EXPECT_HAS(parseError("ply\nformat ascii 1.0\nelement vertex 3\n", "bone.ply"), "bone.ply: file ends inside the header (no end_header line)");
  EXPECT_HAS(parseError("ply\nformat binary_middle_endian 1.0\n", "bone.ply"), "bone.ply: line 2: unknown PLY format 'binary_middle_endian'");
  EXPECT_HAS(parseError("ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n", "bone.ply"),
             "line 4: unknown property type 'quad'");
  EXPECT_HAS(parseError("plx\n", "bone.ply"), "bone.ply: line 1: not a PLY file");
  EXPECT_HAS(parseError("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n", "bone.ply"),
             "bone.ply: line 3: the vertex element lacks a scalar x, y or z property");
  // huge counts are rejected before anything is allocated
  EXPECT_HAS(parseError("ply\nformat binary_little_endian 1.0\nelement vertex 2000000000\nproperty float x\nproperty float y\n"
                        "property float z\nend_header\n0123456789",
                        "bone.ply"),
             "bone.ply: line 7: the header declares 2000000000 vertices but only 10 bytes of data follow");
  EXPECT_HAS(parseError("ply\nformat ascii 1.0\nelement vertex 99999999999\n", "bone.ply"), "line 3: element vertex count 99999999999 is too large");
  // binary: truncated vertex data, a huge list count, an index out of range; byte offsets
  const std::string hb =
      "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
      "element face 1\nproperty list int int vertex_indices\nend_header\n";
  Bytes verts;
  for (int i = 0; i < 9; ++i) verts.le(static_cast<float>(i));
  const std::size_t facesAt = hb.size() + 36;
  EXPECT_HAS(parseError(hb + verts.s.substr(0, 30), "b.ply"), "b.ply: byte " + std::to_string(hb.size() + 28) +
                                                                  ": file ends inside element 'vertex' (vertex 2 of 3)");
  EXPECT_HAS(parseError(hb + verts.s + Bytes().le<std::int32_t>(1 << 30).le<std::int32_t>(0).s, "b.ply"),
             "b.ply: byte " + std::to_string(facesAt) + ": file ends inside element 'face' (face 0 of 1) (list of 1073741824 items)");
  EXPECT_HAS(parseError(hb + verts.s + Bytes().le<std::int32_t>(3).le<std::int32_t>(0).le<std::int32_t>(3).le<std::int32_t>(1).s, "b.ply"),
             "b.ply: byte " + std::to_string(facesAt + 8) + ": face 0 has vertex index 3 but the file has 3 vertices");
  Bytes nanVerts;
  for (int i = 0; i < 9; ++i) nanVerts.le(i == 4 ? std::numeric_limits<float>::quiet_NaN() : 0.0f);
  EXPECT_HAS(parseError(hb + nanVerts.s + Bytes().le<std::int32_t>(3).le<std::int32_t>(0).le<std::int32_t>(1).le<std::int32_t>(2).s, "b.ply"),
             "b.ply: byte " + std::to_string(hb.size() + 12) + ": vertex 1 has a non-finite coordinate");
}

// ================================================================================================
// STL

namespace {
std::string binaryStl(const std::vector<std::array<float, 9>>& tris, const std::string& header80 = "binary test") {
  Bytes b;
  std::string h = header80;
  h.resize(80, ' ');
  b.str(h).le(static_cast<std::uint32_t>(tris.size()));
  for (const auto& t : tris) {
    b.le(0.0f).le(0.0f).le(1.0f);
    for (float v : t) b.le(v);
    b.le(static_cast<std::uint16_t>(0));
  }
  return b.s;
}
}  // namespace

TEST(MeshIoStl, AsciiMergesIdenticalVertices) {
  const std::string stl =
      "solid square\n"
      "  facet normal 0 0 1\n    outer loop\n      vertex 0 0 0\n      vertex 1 0 0\n      vertex 1 1 0\n"
      "    endloop\n  endfacet\n"
      "  FACET NORMAL 0 0 1\n    OUTER LOOP\n      VERTEX 0 0 0\n      VERTEX 1 1 0\n      VERTEX 0 1 -0\n"
      "    ENDLOOP\n  ENDFACET\n"
      "endsolid square\n"
      "solid second\n facet normal 0 0 1\n outer loop\n vertex 1 1 0\n vertex 0 1 0\n vertex 0.5 1.5 0.25\n endloop\n endfacet\n"
      "endsolid\n";
  const PolygonMesh m = carpus::parseMesh(stl, "s.stl");
  ASSERT_EQ(m.nVertices(), 5);
  EXPECT_EQ(m.faces, (Faces{{0, 1, 2}, {0, 2, 3}, {2, 3, 4}}));
  expectVertex(m, 3, 0, 1, 0);
  expectVertex(m, 4, 0.5, 1.5, 0.25);
}

TEST(MeshIoStl, BinaryMergesIdenticalVertices) {
  TempDir dir;
  const std::vector<std::array<float, 9>> tris = {{0, 0, 0, 1, 0, 0, 1, 1, 0}, {0, 0, 0, 1, 1, 0, 0, 1, 0}, {1, 0, 0, 1, 1, 0, 0.25f, 0.5f, 3}};
  for (const std::string header : {"binary test", "solid but binary"}) {  // a binary header may start with "solid"
    const PolygonMesh m = carpus::readMesh(dir.write("b.STL", binaryStl(tris, header)));
    ASSERT_EQ(m.nVertices(), 5);
    EXPECT_EQ(m.faces, (Faces{{0, 1, 2}, {0, 2, 3}, {1, 2, 4}}));
    expectVertex(m, 4, 0.25, 0.5, 3);
  }
  EXPECT_EQ(carpus::parseMesh(binaryStl({}), "e.stl").nVertices(), 0);
}

TEST(MeshIoStl, Errors) {
  const std::string two = binaryStl({{0, 0, 0, 1, 0, 0, 1, 1, 0}, {0, 0, 0, 1, 1, 0, 0, 1, 0}});
  EXPECT_HAS(parseError(two.substr(0, two.size() - 7), "t.stl"),
             "t.stl: byte 80: binary STL header says 2 triangles (184 bytes) but the file has 177 bytes");
  EXPECT_HAS(parseError(binaryStl({{0, 0, 0, 1, std::nanf(""), 0, 1, 1, 0}}), "t.stl"),
             "t.stl: byte 108: triangle 0 vertex 1 has a non-finite coordinate");
  EXPECT_HAS(parseError("abc", "t.stl"), "t.stl: byte 3: file is too short for a binary STL");
  const std::string head = "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n";
  EXPECT_HAS(parseError(head + "vertec 1 1 0\nendloop\nendfacet\nendsolid\n", "t.stl"),
             "t.stl: line 6: expected 'vertex' or 'endloop', found 'vertec' (in facet 0)");
  EXPECT_HAS(parseError(head + "vertex 1 1 nan\nendloop\nendfacet\nendsolid\n", "t.stl"), "t.stl: line 6: facet 0 vertex 2 has a non-finite coordinate");
  EXPECT_HAS(parseError(head + "endloop\nendfacet\nendsolid\n", "t.stl"), "line 6: facet 0 has 2 vertices (at least 3 needed)");
  EXPECT_HAS(parseError(head + "vertex 1 1", "t.stl"), "t.stl: line 6: file ends inside facet 0");
  EXPECT_HAS(parseError(head + "vertex 1 1 0\nendloop\nendfacet\n", "t.stl"), "file ends before 'endsolid'");
}

// ================================================================================================
// VTK legacy

namespace {
const std::string kVtkPyrPoints = "POINTS 5 float\n0 0 0 1 0 0\n1 1 0 0 1 0 0.5 0.5 1\n";

/// Binary VTK: the pyramid, points of the given type, classic (4.2) or OFFSETS/CONNECTIVITY (5.1).
std::string binaryVtkPyramid(bool version5, bool doublePoints, bool int64Cells) {
  Bytes b;
  b.str(std::string("# vtk DataFile Version ") + (version5 ? "5.1" : "4.2") + "\nbinary pyramid\nBINARY\nDATASET POLYDATA\n");
  b.str("FIELD FieldData 1\nTIME 1 1 double\n").be(2.5).str("\n");
  b.str(std::string("POINTS 5 ") + (doublePoints ? "double" : "float") + "\n");
  for (const auto& p : kPyr)
    for (double c : p) doublePoints ? b.be(c) : b.be(static_cast<float>(c));
  b.str("\n");
  if (version5) {
    b.str("VERTICES 2 1\nOFFSETS vtktypeint64\n").be<std::int64_t>(0).be<std::int64_t>(1);
    b.str("\nCONNECTIVITY vtktypeint64\n").be<std::int64_t>(4).str("\n");
    b.str("POLYGONS 6 16\n").str(int64Cells ? "OFFSETS vtktypeint64\n" : "OFFSETS vtktypeint32\n");
    auto put = [&](long long v) { int64Cells ? b.be<std::int64_t>(v) : b.be<std::int32_t>(static_cast<std::int32_t>(v)); };
    for (long long o : {0, 4, 7, 10, 13, 16}) put(o);
    b.str(int64Cells ? "\nCONNECTIVITY vtktypeint64\n" : "\nCONNECTIVITY vtktypeint32\n");
    for (const auto& f : kPyrFaces)
      for (int v : f) put(v);
    b.str("\n");
  } else {
    b.str("LINES 1 3\n").be<std::int32_t>(2).be<std::int32_t>(0).be<std::int32_t>(4).str("\n");
    b.str("POLYGONS 5 21\n");
    for (const auto& f : kPyrFaces) {
      b.be<std::int32_t>(static_cast<std::int32_t>(f.size()));
      for (int v : f) b.be<std::int32_t>(v);
    }
    b.str("\n");
  }
  b.str("CELL_DATA 5\nSCALARS cellid int 1\nLOOKUP_TABLE default\n");
  for (int i = 0; i < 5; ++i) b.be<std::int32_t>(i);
  b.str("\nPOINT_DATA 5\nSCALARS height float\nLOOKUP_TABLE default\n");
  for (const auto& p : kPyr) b.be(static_cast<float>(p[2]));
  if (version5) b.str("\nMETADATA\nINFORMATION 1\nNAME L2_NORM_RANGE LOCATION vtkDataArray\nDATA 2 0 1\n\n");
  else b.str("\n");
  b.str("VECTORS disp float\n");
  for (int i = 0; i < 15; ++i) b.be(1.0f);
  b.str("\nLOOKUP_TABLE lut 2\n").str(std::string(8, '\x7f'));
  b.str("\nNORMALS Normals float\n");
  for (int i = 0; i < 5; ++i) b.be(0.0f).be(0.0f).be(1.0f);
  b.str("\nTEXTURE_COORDINATES tc 2 float\n");
  for (int i = 0; i < 10; ++i) b.be(0.5f);
  b.str("\nFIELD FieldData 2\nA 1 5 unsigned_char\n").str("abcde").str("\nB 2 5 double\n");
  for (int i = 0; i < 10; ++i) b.be(1.0);
  b.str("\n");
  return b.s;
}
}  // namespace

TEST(MeshIoVtk, ReadsAsciiClassicCellListsAndSkipsData) {
  const std::string vtk =
      "# vtk DataFile Version 4.2\nascii pyramid\nASCII\n\nDATASET POLYDATA\n" + kVtkPyrPoints +
      "VERTICES 1 2\n1 4\nLINES 1 3\n2 0 1\n"
      "POLYGONS 5 21\n4 0 3 2 1\n3 0 1 4\n3 1 2 4\n3 2 3 4\n3 3 0 4\n"
      "CELL_DATA 7\nSCALARS c int 1\nLOOKUP_TABLE default\n0 1 2 3 4 5 6\n"
      "FIELD FieldData 1\nnames 1 7 float\n0 0 0 0 0 0 0\n"
      "POINT_DATA 5\nSCALARS height double 1\nLOOKUP_TABLE default\n0 0 0 0 1\n"
      "COLOR_SCALARS rgb 3\n1 0 0 1 0 0 1 0 0 1 0 0 1 0 0\n"
      "NORMALS nrm float\n0 0 -1 0 0 -1 0 0 -1 0 0 -1 0 0.6 0.8\n"
      "TENSORS t float\n"
      "1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1\n";
  const PolygonMesh m = carpus::parseMesh(vtk, "a.vtk");
  expectPyramid(m);
  ASSERT_EQ(m.scalars.size(), 1u);
  EXPECT_EQ(m.scalars[0].name, "height");
  EXPECT_EQ(m.scalars[0].values(4), 1.0);
  ASSERT_EQ(m.normals.rows(), 5);
  EXPECT_EQ(m.normals(4, 1), 0.6);
  EXPECT_EQ(m.normals(0, 2), -1.0);
}

TEST(MeshIoVtk, ReadsAsciiVersion5OffsetsAndTriangleStrips) {
  const std::string vtk =
      "# vtk DataFile Version 5.1\nv5\nASCII\nDATASET POLYDATA\n" + kVtkPyrPoints +
      "POLYGONS 2 4\nOFFSETS vtktypeint64\n0 4\nCONNECTIVITY vtktypeint64\n0 3 2 1\n"
      "TRIANGLE_STRIPS 2 6\nOFFSETS vtktypeint64\n0 6\nCONNECTIVITY vtktypeint64\n0 1 4 2 2 3\n";
  const PolygonMesh m = carpus::parseMesh(vtk, "s.vtk");
  // strip 0 1 4 2 2 3 -> (0 1 4) (4 1 2)->alternating (1 4 2) ... degenerate (4 2 2),(2 2 3) dropped
  EXPECT_EQ(m.faces, (Faces{{0, 3, 2, 1}, {0, 1, 4}, {4, 1, 2}}));
  // classic strips: 5 points -> 3 triangles with alternating orientation
  const std::string classic = "# vtk DataFile Version 3.0\nstrip\nASCII\nDATASET POLYDATA\n" + kVtkPyrPoints +
                              "TRIANGLE_STRIPS 1 6\n5 0 1 3 2 4\n";
  EXPECT_EQ(carpus::parseMesh(classic, "c.vtk").faces, (Faces{{0, 1, 3}, {3, 1, 2}, {3, 2, 4}}));
}

TEST(MeshIoVtk, ReadsBinaryClassicAndVersion5) {
  TempDir dir;
  for (bool v5 : {false, true})
    for (bool dbl : {false, true})
      for (bool i64 : {false, true}) {
        SCOPED_TRACE(std::string(v5 ? "5.1" : "4.2") + (dbl ? " double" : " float") + (i64 ? " int64" : " int32"));
        const PolygonMesh m = carpus::readMesh(dir.write("b.vtk", binaryVtkPyramid(v5, dbl, i64)));
        expectPyramid(m);
        ASSERT_EQ(m.scalars.size(), 2u);  // SCALARS height, and FIELD array A (1 component per point)
        EXPECT_EQ(m.scalars[0].name, "height");
        EXPECT_EQ(m.scalars[0].values(4), 1.0);
        EXPECT_EQ(m.scalars[1].name, "A");
        EXPECT_TRUE(m.scalars[1].values == Eigen::VectorXd::LinSpaced(5, 'a', 'e'));
        ASSERT_EQ(m.normals.rows(), 5);
        EXPECT_EQ(m.normals(3, 2), 1.0);
      }
}

// Two files written by VTK 9.1's vtkPolyDataWriter (default 5.1 ASCII) from a vtkSphereSource with
// 3x3 resolution, a point array "dist mm" (stored as FIELD data), cell and field data; the second
// after vtkStripper. The expected triangles of the strips are those of vtkTriangleFilter.
TEST(MeshIoVtk, ReadsFilesWrittenByVtk9) {
  const std::string head =
      "# vtk DataFile Version 5.1\nvtk output\nASCII\nDATASET POLYDATA\nFIELD FieldData 1\nTime 1 1 float\n1.5 \n"
      "POINTS 5 float\n0 0 0.5 0 0 -0.5 0.5 0 3.06162e-17 \n-0.25 0.433013 3.06162e-17 -0.25 -0.433013 3.06162e-17 \n";
  const std::string pointData =
      "POINT_DATA 5\nNORMALS Normals float\n0 0 1 0 0 -1 1 0 6.12323e-17 \n-0.5 0.866025 6.12323e-17 -0.5 -0.866025 6.12323e-17 \n"
      "FIELD FieldData 1\ndist%20mm 1 5 double\n0 0.5 1 1.5 2 \n";
  const std::string polygons =
      "POLYGONS 7 18\nOFFSETS vtktypeint64\n0 3 6 9 12 15 18 \nCONNECTIVITY vtktypeint64\n2 3 0 3 4 0 4 2 0 \n2 1 3 3 1 4 4 1 2 \n\n"
      "CELL_DATA 6\nFIELD FieldData 1\ncellid 1 6 int\n0 1 2 3 4 5 \n";
  const std::string strips =
      "TRIANGLE_STRIPS 3 10\nOFFSETS vtktypeint64\n0 7 10 \nCONNECTIVITY vtktypeint64\n0 2 3 1 4 2 0 3 4 \n0 \n";
  const PolygonMesh m = carpus::parseMesh(head + polygons + pointData, "sphere.vtk");
  ASSERT_EQ(m.nVertices(), 5);
  expectVertex(m, 3, -0.25, 0.433013, 3.06162e-17);
  EXPECT_EQ(m.faces, (Faces{{2, 3, 0}, {3, 4, 0}, {4, 2, 0}, {2, 1, 3}, {3, 1, 4}, {4, 1, 2}}));
  ASSERT_EQ(m.normals.rows(), 5);
  EXPECT_EQ(m.normals(3, 1), 0.866025);
  ASSERT_EQ(m.scalars.size(), 1u);
  EXPECT_EQ(m.scalars[0].name, "dist mm");
  EXPECT_TRUE(m.scalars[0].values == Eigen::VectorXd::LinSpaced(5, 0, 2));
  const PolygonMesh t = carpus::parseMesh(head + strips + pointData, "strips.vtk");
  EXPECT_EQ(t.faces, (Faces{{0, 2, 3}, {3, 2, 1}, {3, 1, 4}, {4, 1, 2}, {4, 2, 0}, {3, 4, 0}}));
}

TEST(MeshIoVtk, Errors) {
  const std::string head = "# vtk DataFile Version 4.2\nt\nASCII\nDATASET POLYDATA\n";  // 4 lines
  EXPECT_HAS(parseError(head + kVtkPyrPoints + "POLYGONS 1 4\n3 0 1 5\n", "x.vtk"),
             "x.vtk: line 8: POLYGONS: face 0 has point index 5 but the file has 5 points");
  EXPECT_HAS(parseError(head + kVtkPyrPoints + "POLYGONS 1 4\n3 0 -1 2\n", "x.vtk"), "x.vtk: line 8: POLYGONS cell 0 has negative point index -1");
  EXPECT_HAS(parseError(head + kVtkPyrPoints + "POLYGONS 1 3\n2 0 1\n", "x.vtk"), "line 8: POLYGONS cell 0 has 2 points (at least 3 needed)");
  EXPECT_HAS(parseError(head + kVtkPyrPoints + "POLYGONS 2 4\n3 0 1 2\n", "x.vtk"), "line 8: POLYGONS declares 2 cells but its list holds 1");
  EXPECT_HAS(parseError(head + kVtkPyrPoints + "POLYGONS 1 4\n5 0 1 2\n", "x.vtk"), "POLYGONS cell 0 has 5 points but only 3 entries remain");
  EXPECT_HAS(parseError(head + "POINTS 2 float\n0 0 0 nan 1 1\n", "x.vtk"), "x.vtk: line 6: vertex 1 has a non-finite coordinate");
  EXPECT_HAS(parseError(head + "POINTS 2 float\n0 0 0 1 one 1\n", "x.vtk"), "x.vtk: line 6: 'one' is not a number (in POINTS)");
  EXPECT_HAS(parseError(head + "POINTS 3 float\n0 0 0\n1 1 1\n", "x.vtk"), "x.vtk: line 7: file ends inside POINTS (expected 9 values, found 6)");
  EXPECT_HAS(parseError(head + "POINTS 1000000000 float\n0 0 0\n", "x.vtk"),
             "x.vtk: line 6: file ends inside POINTS (expected 3000000000 values but only 6 bytes follow)");
  EXPECT_HAS(parseError(head + "POINTS 99999999999 float\n", "x.vtk"), "x.vtk: line 5: 'POINTS' count 99999999999 is too large");
  EXPECT_HAS(parseError(head + "POINTS 1 quad\n", "x.vtk"), "x.vtk: line 5: unsupported data type 'quad' in 'POINTS'");
  EXPECT_HAS(parseError(head + kVtkPyrPoints + "POLYGOMS 1 4\n", "x.vtk"), "x.vtk: line 8: unknown or misplaced keyword 'POLYGOMS'");
  EXPECT_HAS(parseError(head + kVtkPyrPoints + "POINT_DATA 4\n", "x.vtk"), "x.vtk: line 8: POINT_DATA 4 does not match POINTS 5");
  EXPECT_HAS(parseError("# vtk DataFile Version 4.2\nt\nASCII\nDATASET UNSTRUCTURED_GRID\n", "x.vtk"),
             "x.vtk: line 4: only DATASET POLYDATA is supported, found DATASET 'UNSTRUCTURED_GRID'");
  EXPECT_HAS(parseError("# vtk DataFile Version 4.2\nt\nTEXT\n", "x.vtk"), "x.vtk: line 3: expected ASCII or BINARY, found 'TEXT'");
  EXPECT_HAS(parseError("hello\n", "x.vtk"), "x.vtk: line 1: not a legacy VTK file");
  EXPECT_HAS(parseError(head, "x.vtk"), "x.vtk: the file has no POINTS");
  EXPECT_HAS(parseError("# vtk DataFile Version 5.1\nt\nASCII\nDATASET POLYDATA\n" + kVtkPyrPoints +
                            "POLYGONS 2 3\nOFFSETS vtktypeint64\n0 4\nCONNECTIVITY vtktypeint64\n0 1 2\n",
                        "x.vtk"),
             "POLYGONS OFFSETS end at 4 but CONNECTIVITY has 3 entries");
  // binary: truncated POINTS with the byte offset and the expected count
  const std::string bhead = "# vtk DataFile Version 5.1\nvtk output\nBINARY\nDATASET POLYDATA\nPOINTS 4 float\n";
  Bytes pts;
  for (int i = 0; i < 7; ++i) pts.be(1.0f);
  EXPECT_HAS(parseError(bhead + pts.s, "x.vtk"),
             "x.vtk: byte " + std::to_string(bhead.size() + 28) + ": file ends inside POINTS (expected 12 floats from byte " +
                 std::to_string(bhead.size()) + ", only 28 bytes follow)");
  Bytes nanPts;
  for (int i = 0; i < 12; ++i) nanPts.be(i == 7 ? std::numeric_limits<float>::infinity() : 1.0f);
  EXPECT_HAS(parseError(bhead + nanPts.s + "\n", "x.vtk"), "x.vtk: byte " + std::to_string(bhead.size() + 24) + ": vertex 2 has a non-finite coordinate");
  // binary: a FIELD array whose size overflows 64 bits when multiplied out
  EXPECT_HAS(parseError(bhead + nanPts.s.substr(0, 0) + Bytes().be(1.0f).be(1.0f).be(1.0f).be(1.0f).be(1.0f).be(1.0f).be(1.0f).be(1.0f).be(1.0f).be(1.0f).be(1.0f).be(1.0f).s +
                            "\nFIELD f 1\nbig 2147483647 2147483647 double\n",
                        "x.vtk"),
             "file ends inside FIELD array big (expected 4611686014132420609 doubles");
  // binary: huge connectivity count
  EXPECT_HAS(parseError(bhead + pts.s + Bytes().be(1.0f).be(1.0f).be(1.0f).be(1.0f).be(1.0f).s + "\nPOLYGONS 2 2000000000\nOFFSETS vtktypeint64\n" +
                            Bytes().be<std::int64_t>(0).be<std::int64_t>(2000000000).s + "\nCONNECTIVITY vtktypeint64\n",
                        "x.vtk"),
             "file ends inside POLYGONS CONNECTIVITY (expected 2000000000 64-bit ints");
}

// ================================================================================================
// Open Inventor / VRML 1.0

TEST(MeshIoInventor, ReadsNestedShapesWithOffsets) {
  const std::string wrl =
      "#VRML V1.0 ascii\n"
      "# two shapes\n"
      "Separator {\n"
      "  Info { string \"a } brace { in a string\" }\n"
      "  Material { diffuseColor [ 1 0 0, 0 1 0 ] }\n"
      "  DEF Shape1 Separator {\n"
      "    Coordinate3 { point [ 0 0 0, 1 0 0, 1 1 0, 0 1 0, 0.5 0.5 1, ] }  # trailing comma\n"
      "    IndexedFaceSet { coordIndex [ 0, 3, 2, 1, -1, 0, 1, 4, -1 ] }\n"
      "  }\n"
      "  Separator {\n"
      "    Transform { translation 1 2 3 }\n"
      "    Coordinate3 { point [ 10 0 0, 11 0 0, 10 1 0 ] }\n"
      "    ShapeHints { vertexOrdering COUNTERCLOCKWISE }\n"
      "    IndexedFaceSet { coordIndex [ 0, 1, 2 ] }\n"  // last face without -1
      "    UnknownNode { field [ 1 2 3 ] child { x 1 } }\n"
      "  }\n"
      "}\n";
  const PolygonMesh m = carpus::parseMesh(wrl, "two.wrl");
  ASSERT_EQ(m.nVertices(), 8);
  expectVertex(m, 4, 0.5, 0.5, 1);
  expectVertex(m, 5, 10, 0, 0);
  expectVertex(m, 7, 10, 1, 0);
  EXPECT_EQ(m.faces, (Faces{{0, 3, 2, 1}, {0, 1, 4}, {5, 6, 7}}));
  // Inventor header; a Coordinate3 inside a Separator ends with it
  const std::string iv =
      "#Inventor V2.1 ascii\n\nSeparator {\n Coordinate3 { point [ 0 0 0, 1 0 0, 0 1 0, 1 1 1 ] }\n"
      " Separator { Coordinate3 { point [ 5 5 5, 6 6 6, 7 7 7 ] } IndexedFaceSet { coordIndex [ 0, 1, 2, -1 ] } }\n"
      " IndexedFaceSet { coordIndex [ 0, 1, 3, -1, 1, 2, 3, -1 ] }\n}\n";
  const PolygonMesh b = carpus::parseMesh(iv, "b.iv");
  ASSERT_EQ(b.nVertices(), 7);
  EXPECT_EQ(b.faces, (Faces{{4, 5, 6}, {0, 1, 3}, {1, 2, 3}}));
}

TEST(MeshIoInventor, Errors) {
  const std::string head = "#VRML V1.0 ascii\nSeparator {\nCoordinate3 { point [ 0 0 0, 1 0 0, 0 1 0 ] }\n";
  EXPECT_HAS(parseError(head + "IndexedFaceSet { coordIndex [ 0, 1, 3, -1 ] }\n}\n", "s.wrl"),
             "s.wrl: line 4: face 0 has vertex index 3 but its Coordinate3 has 3 points");
  EXPECT_HAS(parseError(head + "IndexedFaceSet { coordIndex [ 0, 1, -2, -1 ] }\n}\n", "s.wrl"), "s.wrl: line 4: face 0 has negative vertex index -2");
  EXPECT_HAS(parseError(head + "IndexedFaceSet { coordIndex [ 0, 1, -1 ] }\n}\n", "s.wrl"), "line 4: face 0 has 2 vertices (at least 3 needed)");
  EXPECT_HAS(parseError(head + "IndexedFaceSet { coordIndex [ 0, 1, 2, -1 ] }\n", "s.wrl"), "file ends inside a node (missing '}')");
  EXPECT_HAS(parseError(head + "}\n}\n", "s.wrl"), "s.wrl: line 5: unmatched '}'");
  EXPECT_HAS(parseError("#VRML V1.0 ascii\nCoordinate3 { point [ 0 0 0, 1 nan 0 ] }\n", "s.wrl"), "s.wrl: line 2: vertex 1 has a non-finite coordinate");
  EXPECT_HAS(parseError("#VRML V1.0 ascii\nCoordinate3 { point [ 0 0 0, 1 0 ] }\n", "s.wrl"), "line 2: Coordinate3 point list has 5 numbers, not a multiple of 3");
  EXPECT_HAS(parseError("#VRML V1.0 ascii\nIndexedFaceSet { coordIndex [ 0 1 2 ] }\n", "s.wrl"), "line 2: IndexedFaceSet coordIndex before any Coordinate3");
  EXPECT_HAS(parseError("#VRML V2.0 utf8\n", "s.wrl"), "s.wrl: line 1: VRML 2.0 / X3D is not supported");
  EXPECT_HAS(parseError("#Inventor V2.1 binary\n", "s.iv"), "s.iv: line 1: only ASCII files are supported");
  EXPECT_HAS(parseError("Separator {}\n", "s.iv"), "s.iv: line 1: expected the header '#VRML V1.0 ascii' or '#Inventor V2.1 ascii'");
  EXPECT_HAS(parseError("#VRML V1.0 ascii\n" + std::string(100000, '{'), "deep.wrl"), "nodes nested deeper than 500 levels");
}

// ================================================================================================
// Common reading behaviour

TEST(MeshIoRead, FileErrorsAndExtensions) {
  TempDir dir;
  EXPECT_HAS(readError(dir.file("missing.ply")), dir.file("missing.ply") + ": cannot open file: No such file or directory");
  EXPECT_HAS(readError(dir.write("m.xyz", "1 2 3\n")), "m.xyz: unknown mesh file extension '.xyz' (expected one of .obj .off .ply .stl .vtk .iv .wrl)");
  EXPECT_HAS(readError(dir.file("noext")), "noext: unknown mesh file extension ''");
  fs::create_directories(dir.path() / "folder.obj");
  EXPECT_HAS(readError(dir.file("folder.obj")), "folder.obj: is a directory, not a file");
  if (fs::exists("/dev/zero")) {  // a device would never end: refused
    fs::create_symlink("/dev/zero", dir.path() / "zero.stl");
    EXPECT_HAS(readError(dir.file("zero.stl")), "zero.stl: is not a regular file");
  }
  EXPECT_TRUE(carpus::isMeshFileExtension("A.WRL"));
  EXPECT_FALSE(carpus::isMeshFileExtension("a.obj.gz"));
  if (::geteuid() != 0) {  // root reads any file
    const std::string locked = dir.write("locked.off", "OFF\n0 0 0\n");
    fs::permissions(locked, fs::perms::none);
    EXPECT_HAS(readError(locked), "locked.off: cannot open file: Permission denied");
  }
}

TEST(MeshIoRead, UnitScaleMultipliesCoordinatesOnly) {
  carpus::MeshReadOptions o;
  o.unitScale = 1000;
  const PolygonMesh m = carpus::parseMesh("NOFF\n3 1 0\n0.001 0 0 0 0 1\n0 0.002 0 0 0 1\n0 0 0.5 0 0 1\n3 0 1 2\n", "m.off", o);
  expectVertex(m, 0, 1, 0, 0);
  expectVertex(m, 1, 0, 2, 0);
  expectVertex(m, 2, 0, 0, 500);
  EXPECT_EQ(m.normals(0, 2), 1.0);
  o.unitScale = -1;
  EXPECT_HAS(errorOf([&] { carpus::parseMesh("OFF\n0 0 0\n", "m.off", o); }), "m.off: MeshReadOptions::unitScale must be positive and finite");
  o.unitScale = 1e308;
  EXPECT_HAS(errorOf([&] { carpus::parseMesh("OFF\n1 0 0\n10 0 0\n", "m.off", o); }), "m.off: vertex 0 is not finite after scaling");
}

// Truncations at every length and random byte changes of small valid files of every format must
// give a mesh or an InvalidInput, never another exception or a crash.
TEST(MeshIoRead, DamagedFilesGiveInvalidInputOnly) {
  const std::vector<std::pair<std::string, std::string>> files = {
      {"f.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 0.5 1\nvn 0 0 1\nf 1//1 4//1 3//1 2//1\nf 1 2 5\nf -4 -3 -1\n"},
      {"f.off", "OFF\n5 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0.5 0.5 1\n4 0 3 2 1\n3 0 1 4\n"},
      {"a.ply", plyPyramid("ascii", false, "uchar", "int")},
      {"l.ply", plyPyramid("binary_little_endian", true, "uchar", "int")},
      {"b.ply", plyPyramid("binary_big_endian", false, "int", "uint")},
      {"b.stl", binaryStl({{0, 0, 0, 1, 0, 0, 1, 1, 0}, {0, 0, 0, 1, 1, 0, 0, 1, 0}})},
      {"a.stl", "solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 1 1 0\nendloop\nendfacet\nendsolid s\n"},
      {"4.vtk", binaryVtkPyramid(false, false, false)},
      {"5.vtk", binaryVtkPyramid(true, true, true)},
      {"a.vtk", "# vtk DataFile Version 4.2\nt\nASCII\nDATASET POLYDATA\n" + kVtkPyrPoints +
                    "POLYGONS 2 8\n3 0 1 4\n3 1 2 4\nTRIANGLE_STRIPS 1 5\n4 0 1 3 2\nPOINT_DATA 5\nSCALARS s float\nLOOKUP_TABLE default\n1 2 3 4 5\n"},
      {"s.wrl", "#VRML V1.0 ascii\nSeparator { Coordinate3 { point [ 0 0 0, 1 0 0, 0 1 0 ] } IndexedFaceSet { coordIndex [ 0, 1, 2, -1 ] } }\n"}};
  std::mt19937 rng(12345);
  const char* env = std::getenv("CARPUS_IO_FUZZ_TRIALS");  // more trials for a longer local run
  const int trials = env ? std::max(1, std::atoi(env)) : 400;
  int meshes = 0, errors = 0;
  auto tryParse = [&](const std::string& content, const std::string& name) {
    try {
      const PolygonMesh m = carpus::parseMesh(content, name);
      for (const auto& f : m.faces) {
        ASSERT_GE(f.size(), 3u);
        for (int v : f) ASSERT_TRUE(v >= 0 && v < m.nVertices()) << name;
      }
      ASSERT_TRUE(m.vertices.allFinite());
      ++meshes;
    } catch (const carpus::InvalidInput& e) {
      ASSERT_EQ(std::string(e.what()).rfind(name + ": ", 0), 0u) << e.what();
      ++errors;
    }
  };
  for (const auto& [name, content] : files) {
    SCOPED_TRACE(name);
    ASSERT_NO_THROW(carpus::parseMesh(content, name));
    for (std::size_t n = 0; n < content.size(); ++n) tryParse(content.substr(0, n), name);
    for (int trial = 0; trial < trials; ++trial) {
      std::string c = content;
      const int changes = 1 + static_cast<int>(rng() % 4);
      for (int k = 0; k < changes; ++k) {
        const std::size_t at = rng() % c.size();
        switch (rng() % 4) {
          case 0: c[at] = static_cast<char>(rng() % 256); break;
          case 1: c[at] = "0123456789-.e \n{}[]#"[rng() % 20]; break;
          case 2: c.erase(at, 1 + rng() % 8); break;
          default: c.insert(at, std::string(1 + rng() % 3, "9-\xff"[rng() % 3])); break;
        }
        if (c.empty()) c = "x";
      }
      tryParse(c, name);
    }
  }
  EXPECT_GT(meshes, 0);
  EXPECT_GT(errors, 0);
}

// ================================================================================================
// Writers

namespace {

struct WriteCase {
  std::string name;
  carpus::MeshWriteOptions options;
};

std::vector<WriteCase> exactWriteCases() {
  carpus::MeshWriteOptions plyAscii, vtkBinary;
  plyAscii.ply = carpus::PlyEncoding::Ascii;
  vtkBinary.vtkBinary = true;
  return {{"m.ply", {}}, {"ascii.ply", plyAscii}, {"m.obj", {}}, {"m.vtk", {}}, {"binary.vtk", vtkBinary}};
}

}  // namespace

TEST(MeshIoWrite, RoundTripsExactlyThroughEveryDoubleWriter) {
  TempDir dir;
  const PolygonMesh m = testMesh();
  for (const auto& c : exactWriteCases()) {
    SCOPED_TRACE(c.name);
    const std::string path = dir.file(c.name);
    carpus::writeMesh(path, m, c.options);
    const PolygonMesh r = carpus::readMesh(path);
    ASSERT_EQ(r.nVertices(), m.nVertices());
    EXPECT_TRUE(r.vertices == m.vertices) << r.vertices;
    EXPECT_EQ(r.faces, m.faces);
    ASSERT_EQ(r.normals.rows(), m.normals.rows());
    EXPECT_TRUE(r.normals == m.normals);
    if (c.name.find(".obj") != std::string::npos) {
      EXPECT_TRUE(r.scalars.empty());  // OBJ has no per-vertex scalars
      continue;
    }
    ASSERT_EQ(r.scalars.size(), 2u);
    EXPECT_EQ(r.scalars[0].name, "distance_mm");
    // PLY names are single words; VTK escapes the space as %20 (as VTK does) and reads it back
    EXPECT_EQ(r.scalars[1].name, c.name.find(".ply") != std::string::npos ? "curvature_mean" : "curvature mean");
    EXPECT_TRUE(r.scalars[0].values == m.scalars[0].values);
    EXPECT_TRUE(r.scalars[1].values == m.scalars[1].values);
  }
  EXPECT_EQ(dir.entries(), (std::vector<std::string>{"ascii.ply", "binary.vtk", "m.obj", "m.ply", "m.vtk"}));  // no temporaries left
}

TEST(MeshIoWrite, FileHeadersAreWhatParaViewAndSlicerRead) {
  TempDir dir;
  PolygonMesh m = testMesh();
  carpus::writeMesh(dir.file("h.vtk"), m);
  std::ifstream in(dir.file("h.vtk"));
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(text.rfind("# vtk DataFile Version 4.2\ncarpus mesh\nASCII\nDATASET POLYDATA\nPOINTS 5 double\n", 0), 0u);
  EXPECT_HAS(text, "\nPOLYGONS 3 13\n4 0 1 2 3\n3 0 3 4\n3 1 4 2\nPOINT_DATA 5\nSCALARS distance_mm double 1\nLOOKUP_TABLE default\n");
  EXPECT_HAS(text, "\nSCALARS curvature%20mean double 1\nLOOKUP_TABLE default\n");
  EXPECT_HAS(text, "\nNORMALS Normals double\n");
  carpus::writeMesh(dir.file("h.ply"), m);
  std::ifstream pin(dir.file("h.ply"), std::ios::binary);
  std::string ply((std::istreambuf_iterator<char>(pin)), std::istreambuf_iterator<char>());
  EXPECT_EQ(ply.rfind("ply\nformat binary_little_endian 1.0\n", 0), 0u);
  EXPECT_HAS(ply, "element vertex 5\nproperty double x\nproperty double y\nproperty double z\nproperty double nx\nproperty double ny\n"
                  "property double nz\nproperty double distance_mm\nproperty double curvature_mean\nelement face 3\n"
                  "property list uchar int vertex_indices\nend_header\n");
  const std::size_t body = ply.find("end_header\n") + 11;
  EXPECT_EQ(ply.size() - body, 5u * 8 * 8 + 3 * 1 + 10 * 4);
}

TEST(MeshIoWrite, StlRoundTripIsFloatPrecisionAndFanTriangulated) {
  TempDir dir;
  const PolygonMesh m = testMesh();
  const std::string path = dir.file("m.stl");
  carpus::writeMesh(path, m);
  EXPECT_EQ(fs::file_size(path), 84u + 50u * 4);  // quad -> 2 triangles, + 2 triangles
  const PolygonMesh r = carpus::readMesh(path);
  ASSERT_EQ(r.nVertices(), 5);
  ASSERT_EQ(r.nFaces(), 4);
  // STL keeps no vertex order: map each read vertex to the written one it came from
  std::vector<int> origin(5, -1);
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 5; ++j)
      if ((m.vertices.row(j).cast<float>().cast<double>() - r.vertices.row(i)).norm() == 0) origin[static_cast<std::size_t>(i)] = j;
  for (int i = 0; i < 5; ++i) {
    ASSERT_GE(origin[static_cast<std::size_t>(i)], 0) << "vertex " << i;
    EXPECT_NEAR((r.vertices.row(i) - m.vertices.row(origin[static_cast<std::size_t>(i)])).norm(), 0.0,
                1e-7 * std::max(1.0, m.vertices.row(origin[static_cast<std::size_t>(i)]).norm()));
  }
  const Faces expected = {{0, 1, 2}, {0, 2, 3}, {0, 3, 4}, {1, 4, 2}};
  for (int f = 0; f < 4; ++f)
    for (int k = 0; k < 3; ++k)
      EXPECT_EQ(origin[static_cast<std::size_t>(r.faces[static_cast<std::size_t>(f)][static_cast<std::size_t>(k)])],
                expected[static_cast<std::size_t>(f)][static_cast<std::size_t>(k)]);
}

TEST(MeshIoWrite, LargePolygonsUseIntListCountsInPly) {
  TempDir dir;
  PolygonMesh m;
  const int n = 300;
  m.vertices.resize(n, 3);
  for (int i = 0; i < n; ++i) m.vertices.row(i) << std::cos(2 * M_PI * i / n), std::sin(2 * M_PI * i / n), 0;
  m.faces.emplace_back();
  for (int i = 0; i < n; ++i) m.faces[0].push_back(i);
  for (auto enc : {carpus::PlyEncoding::Binary, carpus::PlyEncoding::Ascii}) {
    carpus::MeshWriteOptions o;
    o.ply = enc;
    carpus::writeMesh(dir.file("big.ply"), m, o);
    const PolygonMesh r = carpus::readMesh(dir.file("big.ply"));
    EXPECT_TRUE(r.vertices == m.vertices);
    EXPECT_EQ(r.faces, m.faces);
  }
}

TEST(MeshIoWrite, InvalidMeshIsRejectedBeforeAnythingIsWritten) {
  TempDir dir;
  const PolygonMesh good = testMesh();
  auto bad = [&](const std::function<void(PolygonMesh&)>& change) {
    PolygonMesh m = good;
    change(m);
    return m;
  };
  const std::vector<std::pair<PolygonMesh, std::string>> cases = {
      {bad([](PolygonMesh& m) { m.vertices(1, 1) = std::nan(""); }), "cannot write an invalid mesh: vertex 1 has a non-finite coordinate"},
      {bad([](PolygonMesh& m) { m.vertices(3, 0) = INFINITY; }), "vertex 3 has a non-finite coordinate"},
      {bad([](PolygonMesh& m) { m.faces[1][2] = 5; }), "face 1 has vertex index 5 but the mesh has 5 vertices"},
      {bad([](PolygonMesh& m) { m.faces[2][0] = -1; }), "face 2 has vertex index -1 but the mesh has 5 vertices"},
      {bad([](PolygonMesh& m) { m.faces[0].resize(2); }), "face 0 has 2 vertices (at least 3 needed)"},
      {bad([](PolygonMesh& m) { m.scalars[1].values.resize(4); }), "scalar array 'curvature mean' has 4 values but the mesh has 5 vertices"},
      {bad([](PolygonMesh& m) { m.normals.conservativeResize(3, 3); }), "the mesh has 3 normals but 5 vertices"},
      {bad([](PolygonMesh& m) { m.normals(4, 0) = std::nan(""); }), "normal 4 has a non-finite component"}};
  for (const auto& [mesh, message] : cases)
    for (const std::string name : {"x.ply", "x.obj", "x.stl", "x.vtk"}) {
      SCOPED_TRACE(name + ": " + message);
      const std::string path = dir.file(name);
      EXPECT_HAS(errorOf([&] { carpus::writeMesh(path, mesh); }), path + ": ");
      EXPECT_HAS(errorOf([&] { carpus::writeMesh(path, mesh); }), message);
      EXPECT_TRUE(dir.entries().empty());  // neither the file nor a temporary
    }
  EXPECT_HAS(errorOf([&] { carpus::validateMesh(cases[0].first, "mine"); }), "mine: invalid mesh: vertex 1 has a non-finite coordinate");
  EXPECT_NO_THROW(carpus::validateMesh(good, "mine"));
}

TEST(MeshIoWrite, FailedWriteKeepsThePreviousFile) {
  TempDir dir;
  const std::string path = dir.file("keep.ply");
  PolygonMesh m = testMesh();
  carpus::writeMesh(path, m);
  const auto before = fs::file_size(path);
  m.vertices(0, 0) = std::nan("");
  EXPECT_HAS(errorOf([&] { carpus::writeMesh(path, m); }), "keep.ply: cannot write an invalid mesh");
  EXPECT_EQ(fs::file_size(path), before);
  EXPECT_TRUE(carpus::readMesh(path).vertices == testMesh().vertices);
  EXPECT_EQ(dir.entries(), std::vector<std::string>{"keep.ply"});
}

TEST(MeshIoWrite, UnwritablePlacesNameThePath) {
  TempDir dir;
  const PolygonMesh m = testMesh();
  const std::string missing = dir.file("no/such/folder/m.ply");
  EXPECT_HAS(errorOf([&] { carpus::writeMesh(missing, m); }), missing + ": cannot create file for writing");
  EXPECT_HAS(errorOf([&] { carpus::writeMesh(missing, m); }), "No such file or directory");
  const std::string notDir = dir.write("file", "x") + "/m.vtk";
  EXPECT_HAS(errorOf([&] { carpus::writeMesh(notDir, m); }), notDir + ": cannot create file for writing");
  EXPECT_HAS(errorOf([&] { carpus::writeMesh(dir.file("m.off"), m); }), "m.off: cannot write meshes with extension '.off' (supported: .ply .obj .stl .vtk)");
}

TEST(MeshIoWrite, ReadOnlyFolderErrorNamesThePath) {
  TempDir dir;
  const PolygonMesh m = testMesh();
  fs::permissions(dir.path(), fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec |
                                  fs::perms::others_read | fs::perms::others_exec);
  fs::create_directories(dir.path() / "ro");
  fs::permissions(dir.path() / "ro", fs::perms::owner_read | fs::perms::owner_exec | fs::perms::group_read |
                                         fs::perms::group_exec | fs::perms::others_read | fs::perms::others_exec);
  const std::string ro = dir.file("ro/m.ply");
  auto attempt = [&]() -> std::string {
    try {
      carpus::writeMesh(ro, m);
    } catch (const carpus::InvalidInput& e) {
      return e.what();
    }
    return "no error";
  };
  std::string message;
  if (::geteuid() != 0) {
    message = attempt();
  } else {  // root may write anywhere: try as user "nobody" in a child process
    int fds[2];
    ASSERT_EQ(::pipe(fds), 0);
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      ::close(fds[0]);
      const std::string r = (::setgid(65534) == 0 && ::setuid(65534) == 0) ? attempt() : "cannot drop privileges";
      const ssize_t w = ::write(fds[1], r.data(), r.size());
      ::_exit(w < 0 ? 1 : 0);
    }
    ::close(fds[1]);
    char buf[4096];
    ssize_t n;
    while ((n = ::read(fds[0], buf, sizeof buf)) > 0) message.append(buf, static_cast<std::size_t>(n));
    ::close(fds[0]);
    int status = 0;
    ::waitpid(pid, &status, 0);
    if (message == "cannot drop privileges") GTEST_SKIP() << "running as root and cannot switch to user nobody";
  }
  EXPECT_HAS(message, ro + ": cannot create file for writing");
  EXPECT_HAS(message, "Permission denied");
  EXPECT_FALSE(fs::exists(ro));
}

// ================================================================================================
// Real data: the Manske carpal meshes (legacy VTK 5.1 binary)

TEST(MeshIoRealData, ManskeCarpalMeshesLoadWithTheirCountsAndRoundTrip) {
  const std::string folder = std::string(CARPUS_SHARED_DATA_DIR) + "/manske-carpal";
  if (!fs::is_directory(folder)) GTEST_SKIP() << "real data folder " << folder << " is absent";
  const std::vector<std::tuple<std::string, int, int, bool>> table = {
      {"ControlSample1_R_Scaphoid_Mesh.vtk", 15642, 31280, true}, {"ControlSample1_R_Lunate_Mesh.vtk", 9988, 19972, true},
      {"ControlSample1_R_Capitate_Mesh.vtk", 19856, 39708, true}, {"ControlSample1_R_Radius_Mesh.vtk", 35847, 71477, false},
      {"ControlSample2_L_Scaphoid_Mesh.vtk", 15467, 30930, true}, {"ControlSample2_L_Lunate_Mesh.vtk", 14851, 29698, true},
      {"ControlSample2_L_Capitate_Mesh.vtk", 21415, 42826, true}, {"InjurySample1_R_Scaphoid_Mesh.vtk", 16251, 32498, true},
      {"InjurySample1_R_Lunate_Mesh.vtk", 11287, 22570, true},    {"InjurySample1_R_Capitate_Mesh.vtk", 20465, 40926, true}};
  TempDir dir;
  for (const auto& [file, nv, nf, closed] : table) {
    SCOPED_TRACE(file);
    const std::string path = folder + "/" + file;
    if (!fs::exists(path)) GTEST_SKIP() << path << " is absent";
    const PolygonMesh m = carpus::readMesh(path);
    ASSERT_EQ(m.nVertices(), nv);
    ASSERT_EQ(m.nFaces(), nf);
    for (const auto& f : m.faces) ASSERT_EQ(f.size(), 3u);
    // every vertex used; closed meshes have every edge in exactly two triangles (V - E + F = 2)
    std::vector<char> used(static_cast<std::size_t>(nv), 0);
    std::map<std::pair<int, int>, int> edges;
    for (const auto& f : m.faces)
      for (int k = 0; k < 3; ++k) {
        used[static_cast<std::size_t>(f[static_cast<std::size_t>(k)])] = 1;
        const int a = f[static_cast<std::size_t>(k)], b = f[static_cast<std::size_t>((k + 1) % 3)];
        ++edges[{std::min(a, b), std::max(a, b)}];
      }
    EXPECT_EQ(std::count(used.begin(), used.end(), 1), nv);
    const bool allShared = std::all_of(edges.begin(), edges.end(), [](const auto& e) { return e.second == 2; });
    EXPECT_EQ(allShared, closed);
    if (closed) {
      EXPECT_EQ(nv - static_cast<int>(edges.size()) + nf, 2);
    }
    // the POINT_DATA holds NORMALS (read) and one SCALARS array
    EXPECT_EQ(m.normals.rows(), nv);
    ASSERT_EQ(m.scalars.size(), 1u);
    // millimetres: a carpal bone is a few cm across
    const double extent = (m.vertices.colwise().maxCoeff() - m.vertices.colwise().minCoeff()).maxCoeff();
    EXPECT_GT(extent, 10.0);
    EXPECT_LT(extent, 100.0);
    if (file.find("Scaphoid") != std::string::npos || file.find("Radius") != std::string::npos) {
      carpus::MeshWriteOptions vb;
      vb.vtkBinary = true;
      for (const auto& [name, o] : std::vector<std::pair<std::string, carpus::MeshWriteOptions>>{{"r.ply", {}}, {"r.vtk", vb}, {"r.obj", {}}}) {
        carpus::writeMesh(dir.file(name), m, o);
        const PolygonMesh r = carpus::readMesh(dir.file(name));
        EXPECT_TRUE(r.vertices == m.vertices) << name;
        EXPECT_EQ(r.faces, m.faces) << name;
        EXPECT_TRUE(r.normals == m.normals) << name;
      }
      carpus::writeMesh(dir.file("r.stl"), m);
      const PolygonMesh s = carpus::readMesh(dir.file("r.stl"));
      EXPECT_EQ(s.nFaces(), nf);
      EXPECT_EQ(s.nVertices(), nv);  // float32 coordinates: exact, distinct vertices stay distinct
    }
  }
}

// ================================================================================================
// Cross-check with an independent reader (OpenMesh), when the test build links it

#ifdef CARPUS_HAVE_OPENMESH
namespace {
struct OmTraits : OpenMesh::DefaultTraits {
  typedef OpenMesh::Vec3d Point;
  typedef OpenMesh::Vec3d Normal;
};
using OmMesh = OpenMesh::PolyMesh_ArrayKernelT<OmTraits>;

/// Faces equal up to a rotation of each face's vertex list (OpenMesh may start a face elsewhere).
bool sameFace(std::vector<int> a, const std::vector<int>& b) {
  if (a.size() != b.size()) return false;
  for (std::size_t r = 0; r < a.size(); ++r) {
    if (a == b) return true;
    std::rotate(a.begin(), a.begin() + 1, a.end());
  }
  return false;
}

void expectOpenMeshAgrees(const std::string& path, const PolygonMesh& ours, double tolerance) {
  SCOPED_TRACE(path);
  OmMesh om;
  OpenMesh::IO::Options options;
  ASSERT_TRUE(OpenMesh::IO::read_mesh(om, path, options)) << "OpenMesh cannot read " << path;
  ASSERT_EQ(static_cast<int>(om.n_vertices()), ours.nVertices());
  ASSERT_EQ(static_cast<int>(om.n_faces()), ours.nFaces());
  for (const auto vh : om.vertices()) {
    const auto p = om.point(vh);
    for (int k = 0; k < 3; ++k)
      EXPECT_NEAR(p[static_cast<std::size_t>(k)], ours.vertices(vh.idx(), k), tolerance) << "vertex " << vh.idx();
  }
  for (const auto fh : om.faces()) {
    std::vector<int> f;
    for (const auto vh : om.fv_range(fh)) f.push_back(vh.idx());
    EXPECT_TRUE(sameFace(f, ours.faces[static_cast<std::size_t>(fh.idx())])) << "face " << fh.idx();
  }
}
}  // namespace

TEST(MeshIoOpenMesh, IndependentReaderAgreesWithOurReadersAndWriters) {
  TempDir dir;
  // files written by hand in each encoding
  std::vector<std::string> paths = {
      dir.write("hand.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 0.5 1\nf 1 4 3 2\nf 1/1 2/2 5/1\nf 2//1 3//1 5//1\nf 3 4 5\nf -2 -5 -1\n"),
      dir.write("hand.off", "OFF\n5 5 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0.5 0.5 1\n4 0 3 2 1\n3 0 1 4\n3 1 2 4\n3 2 3 4\n3 3 0 4\n"),
      dir.write("ascii.ply", plyPyramid("ascii", false, "uchar", "int", false)),
      dir.write("le.ply", plyPyramid("binary_little_endian", true, "uchar", "int", false)),
      dir.write("be.ply", plyPyramid("binary_big_endian", false, "int", "int", false)),
      dir.write("hand.stl", binaryStl({{0, 0, 0, 1, 0, 0, 1, 1, 0}, {0, 0, 0, 1, 1, 0, 0, 1, 0}, {1, 1, 0, 1, 0, 0, 0.25f, 0.5f, 3}})),
      dir.write("ascii.stl", "solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 1 1 0\nendloop\nendfacet\n"
                             "facet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 1 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid s\n")};
  for (const auto& p : paths) expectOpenMeshAgrees(p, carpus::readMesh(p), 1e-12);
  // files written by carpus
  const PolygonMesh m = testMesh();
  carpus::MeshWriteOptions ascii;
  ascii.ply = carpus::PlyEncoding::Ascii;
  carpus::writeMesh(dir.file("w.ply"), m);
  carpus::writeMesh(dir.file("wa.ply"), m, ascii);
  carpus::writeMesh(dir.file("w.obj"), m);
  for (const std::string n : {"w.ply", "wa.ply", "w.obj"}) expectOpenMeshAgrees(dir.file(n), m, 1e-9 * 1e10);
  carpus::writeMesh(dir.file("w.stl"), m);
  expectOpenMeshAgrees(dir.file("w.stl"), carpus::readMesh(dir.file("w.stl")), 0.0);
}
#endif

// ================================================================================================
// AtomicFile

TEST(AtomicFile, CommitWritesTheFileAndLeavesNoTemporary) {
  TempDir dir;
  const std::string path = dir.file("out.txt");
  {
    carpus::AtomicFile f(path);
    f.stream() << "hello " << 42;
    EXPECT_FALSE(fs::exists(path));
    EXPECT_TRUE(fs::exists(f.temporaryPath()));
    EXPECT_EQ(f.temporaryPath().rfind(path + ".tmp." + std::to_string(::getpid()), 0), 0u);
    f.commit();
    EXPECT_TRUE(f.committed());
  }
  std::ifstream in(path);
  std::string s;
  std::getline(in, s);
  EXPECT_EQ(s, "hello 42");
  EXPECT_EQ(dir.entries(), std::vector<std::string>{"out.txt"});
}

TEST(AtomicFile, ExceptionDuringWritingLeavesNothing) {
  TempDir dir;
  const std::string path = dir.file("out.bin");
  EXPECT_THROW(carpus::writeFileAtomically(path,
                                           [](std::ostream& os) {
                                             os << std::string(100000, 'x');
                                             throw std::runtime_error("failure halfway");
                                           }),
               std::runtime_error);
  EXPECT_TRUE(dir.entries().empty());
  // with an existing file: the old content stays
  carpus::writeFileAtomically(path, [](std::ostream& os) { os << "old"; });
  EXPECT_THROW(carpus::writeFileAtomically(path,
                                           [](std::ostream& os) {
                                             os << "new content";
                                             throw carpus::InvalidInput("stop");
                                           }),
               carpus::InvalidInput);
  std::ifstream in(path);
  std::string s;
  std::getline(in, s);
  EXPECT_EQ(s, "old");
  EXPECT_EQ(dir.entries(), std::vector<std::string>{"out.bin"});
}

TEST(AtomicFile, UncommittedFileIsRemovedAndErrorsNameThePath) {
  TempDir dir;
  std::string temp;
  {
    carpus::AtomicFile f(dir.file("never.txt"));
    f.stream() << "data";
    temp = f.temporaryPath();
    EXPECT_TRUE(fs::exists(temp));
  }
  EXPECT_FALSE(fs::exists(temp));
  EXPECT_TRUE(dir.entries().empty());
  const std::string bad = dir.file("missing/x.txt");
  EXPECT_HAS(errorOf([&] { carpus::AtomicFile f(bad); }), bad + ": cannot create file for writing");
  // rename onto a non-empty directory fails: the error names the path, the temporary is removed
  fs::create_directories(dir.path() / "target.txt" / "inner");
  const std::string target = dir.file("target.txt");
  EXPECT_HAS(errorOf([&] { carpus::writeFileAtomically(target, [](std::ostream& os) { os << "x"; }); }),
             target + ": cannot replace the file");
  EXPECT_EQ(dir.entries(), std::vector<std::string>{"target.txt"});
}

TEST(AtomicFile, StaleTemporaryFilesOfDeadProcessesAreRemoved) {
  TempDir dir;
  fs::create_directories(dir.path() / "sub");
  const std::string own = std::to_string(static_cast<long>(::getpid()));
  // 999999999 is above any Linux pid_max, so no such process exists.
  dir.write("a.ply.tmp.999999999.0", "x");
  dir.write("sub/b.csv.tmp.999999999.7", "x");
  dir.write("c.json.tmp." + own + ".3", "x");  // this (running) process: kept
  dir.write("d.tmp.12x.1", "x");               // not the pattern
  dir.write("e.tmp.999999999", "x");           // no counter
  dir.write(".tmp.999999999.1", "x");          // no file name before .tmp
  dir.write("f.txt", "x");
  EXPECT_EQ(carpus::removeStaleTemporaryFiles(dir.path().string()), 2);
  EXPECT_EQ(dir.entries(), (std::vector<std::string>{".tmp.999999999.1", "c.json.tmp." + own + ".3", "d.tmp.12x.1",
                                                     "e.tmp.999999999", "f.txt", "sub"}));
  EXPECT_TRUE(fs::is_empty(dir.path() / "sub"));
  EXPECT_EQ(carpus::removeStaleTemporaryFiles((dir.path() / "absent").string()), 0);
}

// Boundary vertices: a closed cube has none; a 3x3 grid of quads has its 12 rim vertices (not the 4
// inner ones); an open tube (4 x 2 quads around an axis) has its two rims of 4.
TEST(MeshBoundary, VerticesOnEdgesOfExactlyOneFace) {
  carpus::PolygonMesh cube;
  cube.vertices.resize(8, 3);
  for (int i = 0; i < 8; ++i) cube.vertices.row(i) << (i & 1), (i >> 1) & 1, (i >> 2) & 1;
  cube.faces = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  EXPECT_TRUE(carpus::boundaryVertexIndices(cube).empty());

  carpus::PolygonMesh grid;
  grid.vertices.resize(16, 3);
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) grid.vertices.row(4 * i + j) << i, j, 0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) grid.faces.push_back({4 * i + j, 4 * (i + 1) + j, 4 * (i + 1) + j + 1, 4 * i + j + 1});
  const std::vector<int> rim = carpus::boundaryVertexIndices(grid);
  EXPECT_EQ(rim.size(), 12u);
  for (int inner : {5, 6, 9, 10}) EXPECT_EQ(std::count(rim.begin(), rim.end(), inner), 0) << inner;
  EXPECT_TRUE(std::is_sorted(rim.begin(), rim.end()));

  carpus::PolygonMesh tube;
  tube.vertices.resize(12, 3);
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 4; ++k) tube.vertices.row(4 * r + k) << std::cos(k * 1.5707963), std::sin(k * 1.5707963), r;
  for (int r = 0; r < 2; ++r)
    for (int k = 0; k < 4; ++k) tube.faces.push_back({4 * r + k, 4 * r + (k + 1) % 4, 4 * (r + 1) + (k + 1) % 4, 4 * (r + 1) + k});
  EXPECT_EQ(carpus::boundaryVertexIndices(tube), (std::vector<int>{0, 1, 2, 3, 8, 9, 10, 11}));
}
