// The bad-input matrix of docs/reliability.md for the surface layer: every reader (each mesh format,
// point clouds, the surface file) and the generator polyhedron, fed the bad cases of the matrix
// (empty, truncated, NaN/inf, huge counts, out-of-range and negative indices, non-manifold and
// degenerate generators, valence 3 and 12 vertices, coincident points, scales 1e-3..1e4 mm). Each
// case expects the exact message (the one quoted in the docs) or a clean success, never a crash.
// Also the inputs found by the fuzzers (fuzz/regressions/) and numerical robustness of the closest
// point at extreme distances and scales.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "carpus/surface/allocator.h"
#include "carpus/surface/closest_point.h"
#include "carpus/surface/error.h"
#include "carpus/surface/mesh_io.h"
#include "carpus/surface/point_cloud_io.h"
#include "carpus/surface/polyhedron.h"
#include "carpus/surface/surface_io.h"
#include "test_util.h"
#include "surface/test_shapes.h"

namespace fs = std::filesystem;
using namespace carpus;
using ::testing::HasSubstr;

using carpus::test::errorOf;
using carpus::test::readText;

namespace {

struct Case {
  const char* name;     ///< file name: its extension picks the reader
  std::string content;  ///< file content
  const char* message;  ///< expected InvalidInput message, "" = read without error
};


std::string le32(std::uint32_t v) { return std::string(reinterpret_cast<const char*>(&v), 4); }
std::string lef(std::initializer_list<float> vs) {
  std::string s;
  for (float v : vs) s.append(reinterpret_cast<const char*>(&v), 4);
  return s;
}
std::string lei(std::initializer_list<std::int32_t> vs) {
  std::string s;
  for (std::int32_t v : vs) s.append(reinterpret_cast<const char*>(&v), 4);
  return s;
}
std::string bed(std::initializer_list<double> vs) {  // big-endian doubles (VTK BINARY)
  std::string s;
  for (double v : vs) {
    char b[8];
    std::memcpy(b, &v, 8);
    for (int i = 7; i >= 0; --i) s += b[i];
  }
  return s;
}
const float kNanF = std::numeric_limits<float>::quiet_NaN();

const std::string kPlyBinaryHeader =
    "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
    "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";

// ---- mesh readers: text formats (messages as carpus prints them)
const std::vector<Case> kMeshCases = {
    {"iv_empty.iv", "",
     "iv_empty.iv: line 1: expected the header '#VRML V1.0 ascii' or '#Inventor V2.1 ascii', found ''"},
    {"iv_nan.iv", "#Inventor V2.1 ascii\nSeparator {\nCoordinate3 { point [ 0 0 0, 1 nan 0, 0 1 0 ] }\n}\n",
     "iv_nan.iv: line 3: vertex 1 has a non-finite coordinate"},
    {"iv_neg.iv", "#Inventor V2.1 ascii\nSeparator {\nCoordinate3 { point [ 0 0 0, 1 0 0, 0 1 0 ] }\nIndexedFaceSet { coordIndex [ 0, -2, 1, -1 ] }\n}\n",
     "iv_neg.iv: line 4: face 0 has negative vertex index -2"},
    {"iv_range.iv", "#Inventor V2.1 ascii\nSeparator {\nCoordinate3 { point [ 0 0 0, 1 0 0, 0 1 0 ] }\nIndexedFaceSet { coordIndex [ 0, 1, 3, -1 ] }\n}\n",
     "iv_range.iv: line 4: face 0 has vertex index 3 but its Coordinate3 has 3 points"},
    {"iv_trunc.iv", "#Inventor V2.1 ascii\nSeparator {\nCoordinate3 { point [ 0 0 0, 1 0 0, 0 1 0 ] }\n",
     "iv_trunc.iv: line 3: file ends inside a node (missing '}')"},
    {"obj_empty.obj", "",
     ""},
    {"obj_huge.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999\n",
     "obj_huge.obj: line 4: face 0 has vertex index 99999999999, too large"},
    {"obj_inf.obj", "v 0 0 inf\n",
     "obj_inf.obj: line 1: vertex 0 has a non-finite coordinate"},
    {"obj_nan.obj", "v 0 nan 0\n",
     "obj_nan.obj: line 1: vertex 0 has a non-finite coordinate"},
    {"obj_neg.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -5 1 2\n",
     "obj_neg.obj: line 4: face 0 has relative vertex index -5 but only 3 vertices precede it"},
    {"obj_overflow.obj", "v 1e999 0 0\n",
     "obj_overflow.obj: line 1: vertex 0 has a non-finite coordinate"},
    {"obj_range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
     "obj_range.obj: line 4: face 0 has vertex index 9 but the file has 3 vertices"},
    {"obj_text.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n",
     "obj_text.obj: line 4: face 0: 'x' is not a vertex index"},
    {"obj_trunc_face.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2",
     "obj_trunc_face.obj: line 4: face 0 has 2 vertices (at least 3 needed)"},
    {"obj_trunc_vertex.obj", "v 0 0 0\nv 1 0",
     "obj_trunc_vertex.obj: line 2: vertex needs 3 coordinates (x y z), found 2"},
    {"obj_zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n",
     "obj_zero.obj: line 4: face 0 has vertex index 0 (OBJ indices start at 1)"},
    {"off_empty.off", "",
     "off_empty.off: empty file (expected an OFF header)"},
    {"off_facesize.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n",
     "off_facesize.off: line 6: face 0 has 2 vertices (at least 3 needed)"},
    {"off_huge.off", "OFF\n1000000000 1000000000 0\n0 0 0\n",
     "off_huge.off: line 2: header says 1000000000 vertices and 1000000000 faces but only 6 bytes follow"},
    {"off_nan.off", "OFF\n3 1 0\n0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n",
     "off_nan.off: line 4: vertex 1 has a non-finite coordinate"},
    {"off_neg.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n",
     "off_neg.off: line 6: face 0 has negative vertex index -1"},
    {"off_negcount.off", "OFF\n-3 1 0\n",
     "off_negcount.off: line 2: negative vertex or face count (-3 1)"},
    {"off_range.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n",
     "off_range.off: line 6: face 0 has vertex index 3 but the file has 3 vertices"},
    {"off_trunc.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n",
     "off_trunc.off: line 4: file ends after 2 of 3 vertices"},
    {"off_truncface.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n",
     "off_truncface.off: line 5: file ends after 0 of 1 faces"},
    {"ply_empty.ply", "",
     "ply_empty.ply: line 1: not a PLY file (first line must be 'ply')"},
    {"ply_huge.ply", "ply\nformat ascii 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n",
     "ply_huge.ply: line 3: element vertex count 4000000000 is too large"},
    {"ply_hugefit.ply", "ply\nformat ascii 1.0\nelement vertex 2000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n",
     "ply_hugefit.ply: line 7: the header declares 2000000000 vertices but only 6 bytes of data follow"},
    {"ply_nan.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n",
     "ply_nan.ply: line 11: vertex 1 has a non-finite coordinate"},
    {"ply_neg.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n",
     "ply_neg.ply: line 13: face 0 has negative vertex index -1"},
    {"ply_noheaderend.ply", "ply\nformat ascii 1.0\nelement vertex 3\n",
     "ply_noheaderend.ply: file ends inside the header (no end_header line)"},
    {"ply_range.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n",
     "ply_range.ply: line 13: face 0 has vertex index 3 but the file has 3 vertices"},
    {"ply_trunc.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n",
     "ply_trunc.ply: line 11: file ends inside element 'vertex' (vertex 2 of 3)"},
    {"stl_empty.stl", "",
     "stl_empty.stl: byte 0: file is too short for a binary STL (0 bytes, at least 84 needed) and is not ASCII STL"},
    {"stla_nan.stl", "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 nan\nvertex 0 1 0\nendloop\nendfacet\nendsolid x\n",
     "stla_nan.stl: line 5: facet 0 vertex 1 has a non-finite coordinate"},
    {"stla_trunc.stl", "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n",
     "stla_trunc.stl: line 5: file ends inside facet 0"},
    {"vtk_empty.vtk", "",
     "vtk_empty.vtk: line 1: not a legacy VTK file (the first line must be '# vtk DataFile Version x.y')"},
    {"vtk_huge.vtk", "# vtk DataFile Version 4.2\nx\nASCII\nDATASET POLYDATA\nPOINTS 1000000000 double\n0 0 0\n",
     "vtk_huge.vtk: line 6: file ends inside POINTS (expected 3000000000 values but only 6 bytes follow)"},
    {"vtk_hugecells.vtk", "# vtk DataFile Version 4.2\nx\nASCII\nDATASET POLYDATA\nPOINTS 3 double\n0 0 0 1 0 0 0 1 0\nPOLYGONS 1000000000 4000000000\n3 0 1 2\n",
     "vtk_hugecells.vtk: line 7: 'POLYGONS' count 4000000000 is too large"},
    {"vtk_nan.vtk", "# vtk DataFile Version 4.2\nx\nASCII\nDATASET POLYDATA\nPOINTS 3 double\n0 0 0 1 nan 0 0 1 0\nPOLYGONS 1 4\n3 0 1 2\n",
     "vtk_nan.vtk: line 6: vertex 1 has a non-finite coordinate"},
    {"vtk_neg.vtk", "# vtk DataFile Version 4.2\nx\nASCII\nDATASET POLYDATA\nPOINTS 3 double\n0 0 0 1 0 0 0 1 0\nPOLYGONS 1 4\n3 0 -1 2\n",
     "vtk_neg.vtk: line 7: POLYGONS cell 0 has negative point index -1"},
    {"vtk_range.vtk", "# vtk DataFile Version 4.2\nx\nASCII\nDATASET POLYDATA\nPOINTS 3 double\n0 0 0 1 0 0 0 1 0\nPOLYGONS 1 4\n3 0 1 5\n",
     "vtk_range.vtk: line 7: POLYGONS: face 0 has point index 5 but the file has 3 points"},
    {"vtk_trunc.vtk", "# vtk DataFile Version 4.2\nx\nASCII\nDATASET POLYDATA\nPOINTS 3 double\n0 0 0 1 0 0\n",
     "vtk_trunc.vtk: line 6: file ends inside POINTS (expected 9 values, found 6)"},
    {"wrl_empty.wrl", "",
     "wrl_empty.wrl: line 1: expected the header '#VRML V1.0 ascii' or '#Inventor V2.1 ascii', found ''"},
    {"wrl_nan.wrl", "#VRML V1.0 ascii\nSeparator {\nCoordinate3 { point [ 0 0 0, 1 nan 0, 0 1 0 ] }\n}\n",
     "wrl_nan.wrl: line 3: vertex 1 has a non-finite coordinate"},
    {"wrl_neg.wrl", "#VRML V1.0 ascii\nSeparator {\nCoordinate3 { point [ 0 0 0, 1 0 0, 0 1 0 ] }\nIndexedFaceSet { coordIndex [ 0, -2, 1, -1 ] }\n}\n",
     "wrl_neg.wrl: line 4: face 0 has negative vertex index -2"},
    {"wrl_range.wrl", "#VRML V1.0 ascii\nSeparator {\nCoordinate3 { point [ 0 0 0, 1 0 0, 0 1 0 ] }\nIndexedFaceSet { coordIndex [ 0, 1, 3, -1 ] }\n}\n",
     "wrl_range.wrl: line 4: face 0 has vertex index 3 but its Coordinate3 has 3 points"},
    {"wrl_trunc.wrl", "#VRML V1.0 ascii\nSeparator {\nCoordinate3 { point [ 0 0 0, 1 0 0, 0 1 0 ] }\n",
     "wrl_trunc.wrl: line 3: file ends inside a node (missing '}')"},
};

// ---- mesh readers: binary encodings
std::vector<Case> binaryMeshCases() {
  const std::string tri = lef({0, 0, 0, 1, 0, 0, 0, 1, 0});
  return {
      {"plyb_trunc.ply", kPlyBinaryHeader + tri.substr(0, 20),
       "plyb_trunc.ply: byte 189: file ends inside element 'vertex' (vertex 1 of 3)"},
      {"plyb_nan.ply", kPlyBinaryHeader + lef({0, 0, 0, 1, kNanF, 0, 0, 1, 0}) + '\3' + lei({0, 1, 2}),
       "plyb_nan.ply: byte 181: vertex 1 has a non-finite coordinate"},
      {"plyb_range.ply", kPlyBinaryHeader + tri + '\3' + lei({0, 1, 7}),
       "plyb_range.ply: byte 214: face 0 has vertex index 7 but the file has 3 vertices"},
      {"plyb_neg.ply", kPlyBinaryHeader + tri + '\3' + lei({0, -4, 1}),
       "plyb_neg.ply: byte 210: face 0 has negative vertex index -4"},
      {"plyb_listcount.ply", kPlyBinaryHeader + tri + '\xff',
       "plyb_listcount.ply: byte 205: file ends inside element 'face' (face 0 of 1) (list of 255 items)"},
      {"stlb_huge.stl", std::string(80, '\0') + le32(1000000000),
       "stlb_huge.stl: byte 80: binary STL header says 1000000000 triangles (50000000084 bytes) but the file has 84 bytes"},
      {"stlb_trunc.stl", std::string(80, '\0') + le32(2) + std::string(50, '\0'),
       "stlb_trunc.stl: byte 80: binary STL header says 2 triangles (184 bytes) but the file has 134 bytes"},
      {"stlb_nan.stl", std::string(80, '\0') + le32(1) + lef({0, 0, 1, 0, 0, 0, 1, kNanF, 0, 0, 1, 0}) + std::string(2, '\0'),
       "stlb_nan.stl: byte 108: triangle 0 vertex 1 has a non-finite coordinate"},
      {"vtkb_trunc.vtk", "# vtk DataFile Version 4.2\nx\nBINARY\nDATASET POLYDATA\nPOINTS 3 double\n" + bed({0, 0, 0, 1, 0}),
       "vtkb_trunc.vtk: byte 109: file ends inside POINTS (expected 9 doubles from byte 69, only 40 bytes follow)"},
      {"iv_deep.iv", "#Inventor V2.1 ascii\n" + [] { std::string s; for (int i = 0; i < 1000; ++i) s += "Separator {"; return s; }(),
       "iv_deep.iv: line 2: nodes nested deeper than 500 levels"},
  };
}

// ---- point clouds
const std::vector<Case> kPointCloudCases = {
    {"pc_4col.xyz", "1 2 3 4\n",
     "pc_4col.xyz: line 1: expected 3 columns (x y z) or 6 (x y z nx ny nz), found 4"},
    {"pc_columns.xyz", "1 2 3\n4 5\n",
     "pc_columns.xyz: line 2: found 2 columns but the first point (line 1) has 3"},
    {"pc_empty.xyz", "",
     ""},
    {"pc_emptyfield.csv", "1,2,3\n4,,6\n",
     "pc_emptyfield.csv: line 2: column 2 is empty"},
    {"pc_inf.csv", "x,y,z\n1,2,3\n4,inf,6\n",
     "pc_inf.csv: line 3: point 1 has a non-finite coordinate"},
    {"pc_mixed.xyz", "1 2 3\n4 5 6 0 0 1\n",
     "pc_mixed.xyz: line 2: found 6 columns but the first point (line 1) has 3"},
    {"pc_nan.xyz", "1 2 3\n4 nan 6\n",
     "pc_nan.xyz: line 2: point 1 has a non-finite coordinate"},
    {"pc_onlyheader.csv", "x,y,z\n",
     ""},
    {"pc_ptscount.pts", "5\n1 2 3\n4 5 6\n",
     "pc_ptscount.pts: the point count line says 5 points but the file has 2"},
    {"pc_ptshuge.pts", "99999999999999\n1 2 3\n",
     "pc_ptshuge.pts: the point count line says 99999999999999 points but the file has 1"},
    {"pc_text.xyz", "1 2 3\n4 abc 6\n",
     "pc_text.xyz: line 2: 'abc' (column 2) is not a number"},};

// ---- generator polyhedra (parseMesh + Polyhedron::fromMesh, i.e. readPolyhedron of the file)
const std::string kTet = "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\n";
const std::vector<Case> kGeneratorCases = {
    {"g_empty.obj", "",
     "g_empty.obj: has no vertices"},
    {"g_nofaces.obj", "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\n",
     "g_nofaces.obj: has no faces"},
    {"g_isolated.obj", "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nv 5 5 5\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 3 1 4\n",
     "g_isolated.obj: vertex 4 is used by no face (isolated)"},
    {"g_repeated.obj", "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 3 3 2\nf 1 2 4\nf 2 3 4\nf 3 1 4\n",
     "g_repeated.obj: face 0 has a repeated vertex 2"},
    {"g_orient.obj", "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 2 3\nf 1 2 4\nf 2 3 4\nf 3 1 4\n",
     "g_orient.obj: faces 0 and 1 traverse edge 0->1 in the same direction (inconsistent orientation)"},
    {"g_nonmanifold_edge.obj", "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nv 0 -10 0\nf 1 2 3\nf 2 1 4\nf 1 2 5\n",
     "g_nonmanifold_edge.obj: edge (0, 1) is non-manifold: shared by faces 0, 1 and 2; a manifold edge has at most 2 faces"},
    {"g_bowtie.obj", "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nv 0 0 -10\nv -10 0 0\nv 0 -10 0\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 3 1 4\nf 1 6 7\nf 1 5 6\nf 1 7 5\nf 5 7 6\n",
     "g_bowtie.obj: vertex 0 is non-manifold: its faces form more than one fan (3 of 6 faces are reached around it)"},
    {"g_zero_area.obj", "v 0 0 0\nv 10 0 0\nv 20 0 0\nv 0 0 10\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 3 1 4\n",
     "g_zero_area.obj: face 0 is degenerate (area 0)"},
    {"g_coincident.obj", "v 0 0 0\nv 10 0 0\nv 10 0 0\nv 0 0 10\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 3 1 4\n",
     "g_coincident.obj: face 0 is degenerate: its vertices 2 and 1 coincide"},
    {"g_nan.obj", "v 0 0 0\nv 10 0 nan\n",
     "g_nan.obj: line 2: vertex 1 has a non-finite coordinate"},
    {"g_range.obj", "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 2 7\n",
     "g_range.obj: line 5: face 0 has vertex index 7 but the file has 4 vertices"},
};

/// A cone over a regular n-gon (apex valence n, base an n-gon face) or, with `bipyramid`, two
/// triangle fans (both apices of valence n): the valence-12 generators of the matrix.
PolygonMesh coneMesh(int n, bool bipyramid) {
  PolygonMesh m;
  const int apices = bipyramid ? 2 : 1;
  m.vertices.resize(apices + n, 3);
  m.vertices.row(0) << 0, 0, 10;
  if (bipyramid) m.vertices.row(1) << 0, 0, -10;
  for (int i = 0; i < n; ++i)
    m.vertices.row(apices + i) << 10 * std::cos(2 * M_PI * i / n), 10 * std::sin(2 * M_PI * i / n), 0;
  for (int i = 0; i < n; ++i) m.faces.push_back({0, apices + i, apices + (i + 1) % n});
  if (bipyramid) {
    for (int i = 0; i < n; ++i) m.faces.push_back({1, apices + (i + 1) % n, apices + i});
  } else {
    std::vector<int> base;
    for (int i = n - 1; i >= 0; --i) base.push_back(apices + i);
    m.faces.push_back(base);
  }
  return m;
}

/// Every evaluation of S at a grid of sites is finite with unit normals.
void expectFiniteEverywhere(const ManifoldSurface& S, const std::string& what) {
  for (int q = 0; q < S.nQuads(); ++q)
    for (double s : {0.0, 0.25, 0.5, 1.0})
      for (double t : {0.0, 0.5, 0.75, 1.0}) {
        const SurfacePoint p{q, s, t};
        ASSERT_TRUE(S.position(p).allFinite()) << what << " quad " << q;
        ASSERT_NEAR(S.normal(p).norm(), 1.0, 1e-12) << what << " quad " << q;
      }
}


/// Inputs the fuzzers found (fuzz/regressions/<kind>/), each one file.
std::vector<fs::path> regressionInputs(const std::string& kind) {
  std::vector<fs::path> r;
  const fs::path dir = fs::path(CARPUS_SOURCE_DIR) / "fuzz" / "regressions" / kind;
  if (fs::is_directory(dir))
    for (const auto& e : fs::directory_iterator(dir))
      if (e.is_regular_file()) r.push_back(e.path());
  return r;
}

}  // namespace

// ================================================================================================
// Mesh readers

TEST(BadInput, MeshReadersGiveTheDocumentedMessages) {
  std::vector<Case> cases = kMeshCases;
  for (const Case& c : binaryMeshCases()) cases.push_back(c);
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    EXPECT_EQ(errorOf([&] { parseMesh(c.content, c.name); }), c.message);
  }
  // An empty OBJ is an empty mesh (OBJ has no header); it is the generator check that rejects it.
  EXPECT_EQ(parseMesh("", "empty.obj").nVertices(), 0);
}

TEST(BadInput, MeshFileErrorsStartWithThePath) {
  const fs::path dir = fs::temp_directory_path() / ("carpus_bad_input_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string path = (dir / "cut.off").string();
  std::ofstream(path) << "OFF\n3 1 0\n0 0 0\n1 0 0\n";
  EXPECT_EQ(errorOf([&] { readMesh(path); }), path + ": line 4: file ends after 2 of 3 vertices");
  EXPECT_EQ(errorOf([&] { readPolyhedron(path); }), path + ": line 4: file ends after 2 of 3 vertices");
  fs::remove_all(dir);
}

TEST(BadInput, UnitScaleOverflowAndBadScale) {
  MeshReadOptions o;
  o.unitScale = 1e10;
  EXPECT_EQ(errorOf([&] { parseMesh("v 1e300 0 0\n", "big.obj", o); }),
            "big.obj: vertex 0 is not finite after scaling by unitScale 10000000000");
  o.unitScale = -1;
  EXPECT_EQ(errorOf([&] { parseMesh("v 1 0 0\n", "neg.obj", o); }),
            "neg.obj: MeshReadOptions::unitScale must be positive and finite, got -1");
}

// ================================================================================================
// Point clouds

TEST(BadInput, PointCloudsGiveTheDocumentedMessages) {
  for (const Case& c : kPointCloudCases) {
    SCOPED_TRACE(c.name);
    EXPECT_EQ(errorOf([&] { parsePointCloudText(c.content, c.name); }), c.message);
  }
  // No points at all is not an error of the reader (the fit rejects it: bad_fit_input_test).
  EXPECT_EQ(parsePointCloudText("", "e.xyz").points.rows(), 0);
  EXPECT_EQ(parsePointCloudText("x,y,z\n", "h.csv").points.rows(), 0);
  // Coincident points are data, not an error here.
  EXPECT_EQ(parsePointCloudText("1 2 3\n1 2 3\n", "same.xyz").points.rows(), 2);
}

// ================================================================================================
// Generator polyhedra

TEST(BadInput, GeneratorTopologyAndGeometryErrors) {
  for (const Case& c : kGeneratorCases) {
    SCOPED_TRACE(c.name);
    EXPECT_EQ(errorOf([&] { Polyhedron::fromMesh(parseMesh(c.content, c.name), c.name); }), c.message);
  }
}

TEST(BadInput, Valence3And12VerticesGiveFiniteSmoothSurfaces) {
  // valence 3: every cube corner; valence 12: a cone apex (with a 12-gon face) and a bipyramid.
  for (const auto& [name, mesh] : {std::pair<std::string, PolygonMesh>{"cube", test::cubeMesh()},
                                   {"cone12", coneMesh(12, false)},
                                   {"bipyramid12", coneMesh(12, true)}}) {
    SCOPED_TRACE(name);
    const Polyhedron g = Polyhedron::fromMesh(mesh, name);
    int maxValence = 0, minValence = 100;
    for (int v = 0; v < g.topology.nVertices(); ++v) {
      maxValence = std::max(maxValence, g.topology.valence(v));
      minValence = std::min(minValence, g.topology.valence(v));
    }
    if (name == "cube") EXPECT_EQ(maxValence, 3);
    else EXPECT_EQ(maxValence, 12);
    EXPECT_EQ(minValence, name == "bipyramid12" ? 4 : 3);
    const ManifoldSurface S = ManifoldSurface::fromGenerator(g);
    expectFiniteEverywhere(S, name);
    // The closest point of every generator vertex (incl. the valence-12 apex) is finite and near.
    const SurfaceQuery Q(S);
    for (int v = 0; v < g.topology.nVertices(); ++v) {
      const ClosestPoint c = Q.closestPoint(g.positions.row(v).transpose());
      EXPECT_TRUE(c.position.allFinite() && std::isfinite(c.distance) && c.foot.valid()) << "vertex " << v;
      EXPECT_LT(c.distance, 10.0) << "vertex " << v;
    }
  }
}

TEST(BadInput, ScalesFrom1em3To1e4MmGiveTheSameSurfaceScaled) {
  const PolygonMesh unit = test::cubeMesh();  // 10 mm
  const ManifoldSurface S1 = ManifoldSurface::fromGenerator(Polyhedron::fromMesh(unit, "cube"));
  for (double scale : {1e-4, 1e-2, 1e2, 1e3}) {  // 1e-3 mm and 1e4 mm cubes
    SCOPED_TRACE(scale);
    PolygonMesh m = unit;
    m.vertices *= scale;
    const ManifoldSurface S = ManifoldSurface::fromGenerator(Polyhedron::fromMesh(m, "cube"));
    const SurfaceQuery Q(S);
    const double size = 10 * scale;
    for (int q = 0; q < S.nQuads(); q += 5) {
      const SurfacePoint p{q, 0.3, 0.6};
      EXPECT_LT((S.position(p) - scale * S1.position(p)).norm(), 1e-12 * size);
      // Points offset along the normal come back at the offset (relative accuracy).
      const Eigen::Vector3d x = S.position(p) + 0.05 * size * S.normal(p);
      const ClosestPoint c = Q.closestPoint(x);
      EXPECT_NEAR(c.distance, 0.05 * size, 1e-9 * size);
      EXPECT_EQ(c.status, Status::Success);
    }
  }
}

// ================================================================================================
// Closest point: never NaN, foot inside its quad, for extreme query points

TEST(BadInput, ClosestPointOfExtremePointsIsFiniteAndInsideItsQuad) {
  const ManifoldSurface S = ManifoldSurface::fromGenerator(test::poly(test::genus2Mesh()));
  const SurfaceQuery Q(S);
  const Eigen::Vector3d centre = S.manifoldPositions().colwise().mean();
  std::vector<Eigen::Vector3d> xs = {centre, Eigen::Vector3d::Zero(), S.manifoldPositions().row(0).transpose()};
  for (double r : {1e3, 1e6, 1e9, 1e12})
    for (const Eigen::Vector3d& d : {Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(0, -1, 0), Eigen::Vector3d(0, 0, 1),
                                    Eigen::Vector3d(1, 1, 1).normalized()})
      xs.push_back(centre + r * d);
  // exactly on generator and manifold vertices (corners of several quads), and a hair off them
  for (Eigen::Index v = 0; v < S.manifoldPositions().rows(); v += 7) {
    xs.push_back(S.manifoldPositions().row(v).transpose());
    xs.push_back(S.manifoldPositions().row(v).transpose() + Eigen::Vector3d::Constant(1e-300));
  }
  for (const Eigen::Vector3d& x : xs) {
    const ClosestPoint c = Q.closestPoint(x);
    ASSERT_TRUE(c.foot.valid()) << x.transpose();
    ASSERT_TRUE(c.position.allFinite() && c.normal.allFinite()) << x.transpose();
    ASSERT_TRUE(std::isfinite(c.distance) && std::isfinite(c.signedDistance)) << x.transpose();
    EXPECT_NEAR(c.normal.norm(), 1.0, 1e-12);
    EXPECT_NEAR(c.distance, (x - c.position).norm(), 1e-9 * std::max(1.0, c.distance));
    EXPECT_TRUE(c.status == Status::Success || c.status == Status::NoConvergence);
  }
  // Batch and warm start over the same points agree with single queries for 1 and 2 threads.
  Eigen::MatrixX3d X(static_cast<Eigen::Index>(xs.size()), 3);
  for (std::size_t i = 0; i < xs.size(); ++i) X.row(static_cast<Eigen::Index>(i)) = xs[i].transpose();
  const auto a = Q.closestPoints(X, 1), b = Q.closestPoints(X, 2);
  for (std::size_t i = 0; i < xs.size(); ++i) {
    EXPECT_EQ(a[i].distance, b[i].distance) << i;
    EXPECT_EQ(a[i].foot.quad, b[i].foot.quad) << i;
  }
  // A seed outside its quad's square is rejected, not followed.
  EXPECT_THROW(Q.closestPointFrom(centre, SurfacePoint{0, 1.5, 0.5}), InvalidInput);
  EXPECT_THROW(Q.closestPointFrom(centre, SurfacePoint{S.nQuads(), 0.5, 0.5}), InvalidInput);
}

// ================================================================================================
// Surface file

TEST(BadInput, SurfaceFileMatrix) {
  const ManifoldSurface S = ManifoldSurface::fromGenerator(test::poly(test::cubeMesh()));
  const std::string good = formatSurface(S);
  auto error = [](const std::string& content) { return errorOf([&] { parseSurface(content, "b.surface"); }); };
  EXPECT_EQ(error(""), "b.surface: file ends after line 0 (truncated); expected the header 'carpus-surface 1'");
  EXPECT_EQ(error("carpus-surface 2\n"), "b.surface: line 1: unsupported surface file version 2 (this carpus reads version 1)");
  // Truncated at every 5 % of the file: always a clean error naming the file.
  for (int percent = 5; percent < 100; percent += 5) {
    const std::string cut = good.substr(0, good.size() * percent / 100);
    const std::string m = error(cut);
    EXPECT_EQ(m.rfind("b.surface: ", 0), 0u) << percent << "%: " << m;
  }
  // NaN / inf in a control point.
  for (const char* bad : {"nan", "inf", "-inf", "0x1p+5000"}) {
    std::string t = good;
    const auto cp = t.find("control_points ");
    const auto row = t.find('\n', cp) + 1;
    t.replace(row, t.find(' ', row) - row, bad);
    EXPECT_THAT(error(t), HasSubstr("non-finite")) << bad;
  }
  // A huge count is compared with the file length before anything is allocated.
  std::string t = good;
  const auto cp = t.find("control_points ");
  t.replace(cp, t.find('\n', cp) - cp, "control_points 4000000000000");
  EXPECT_THAT(error(t), HasSubstr("b.surface: line"));
}

// ================================================================================================
// Inputs found by the fuzzers: each is rejected with a clean InvalidInput.

TEST(BadInput, FuzzerRegressionInputs) {
  const std::vector<std::pair<std::string, std::string>> meshKinds = {
      {"obj", ".obj"}, {"off", ".off"}, {"ply", ".ply"}, {"stl", ".stl"}, {"vtk", ".vtk"}, {"iv", ".iv"}, {"wrl", ".wrl"}};
  int n = 0;
  for (const auto& [kind, ext] : meshKinds)
    for (const fs::path& p : regressionInputs(kind)) {
      ++n;
      EXPECT_NE(errorOf([&] { parseMesh(readText(p), p.filename().string() + ext); }), "") << p;
    }
  for (const fs::path& p : regressionInputs("polyhedron")) {
    ++n;
    EXPECT_NE(errorOf([&] { Polyhedron::fromMesh(parseMesh(readText(p), "r.obj"), "r.obj"); }), "") << p;
  }
  for (const fs::path& p : regressionInputs("point_cloud"))
    for (const char* name : {"r.xyz", "r.csv", "r.pts"}) {
      ++n;
      EXPECT_NE(errorOf([&] { parsePointCloudText(readText(p), name); }), "") << p << " as " << name;
    }
  for (const fs::path& p : regressionInputs("surface_file")) {
    ++n;
    EXPECT_NE(errorOf([&] { parseSurface(readText(p), "r.surface"); }), "") << p;
  }
  RecordProperty("inputs", n);
}

// The allocator tuning of the carpus tool and benchmarks (allocator.h): on glibc both settings are
// accepted (a mmap threshold above 32 MB would be refused on 64-bit systems). AddressSanitizer brings
// its own allocator, which ignores mallopt.
#if defined(__SANITIZE_ADDRESS__)
#define CARPUS_TEST_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define CARPUS_TEST_ASAN 1
#endif
#endif
TEST(Allocator, RetainFreedMemoryIsAcceptedByGlibc) {
#if defined(CARPUS_TEST_ASAN)
  GTEST_SKIP() << "AddressSanitizer's allocator replaces glibc's: mallopt does not apply";
#elif defined(__GLIBC__)
  EXPECT_TRUE(carpus::retainFreedMemory());
#else
  EXPECT_FALSE(carpus::retainFreedMemory());
#endif
}

// The retained heap is advised for transparent huge pages (allocator.cpp): the kernel lists the advice
// as "hg" among a mapping's VmFlags in /proc/self/smaps.
TEST(Allocator, RetainedHeapIsAdvisedForHugePages) {
#if defined(CARPUS_TEST_ASAN)
  GTEST_SKIP() << "AddressSanitizer's allocator replaces glibc's";
#elif !defined(__GLIBC__)
  GTEST_SKIP() << "glibc only";
#else
  std::ifstream thp("/sys/kernel/mm/transparent_hugepage/enabled");
  std::string mode((std::istreambuf_iterator<char>(thp)), std::istreambuf_iterator<char>());
  if (!thp || mode.find("[never]") != std::string::npos)
    GTEST_SKIP() << "transparent huge pages are off or absent on this kernel";
  ASSERT_TRUE(carpus::retainFreedMemory());
  std::ifstream smaps("/proc/self/smaps");
  ASSERT_TRUE(smaps) << "no /proc/self/smaps";
  std::string line;
  bool advised = false;
  while (std::getline(smaps, line))
    if (line.rfind("VmFlags:", 0) == 0 && (line + " ").find(" hg ") != std::string::npos) advised = true;
  EXPECT_TRUE(advised) << "no mapping of this process carries the huge-page advice";
#endif
}
