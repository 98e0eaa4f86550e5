// Mesh readers: one small parser per format (OBJ, OFF, PLY, STL, VTK legacy, Open Inventor / VRML 1.0).
// Every error names the file, then the line (text) or byte offset (binary data), then the problem.
// No count from a file header is trusted for an allocation before it was compared with the number
// of bytes that are left in the file.
#include "carpus/surface/mesh_io.h"

#include <sys/stat.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <climits>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <unordered_map>
#include <vector>

#include "carpus/surface/error.h"
#include "file_util.h"

namespace carpus {

using detail::lowerExtension;
using detail::readWholeFile;
using detail::parseDouble;

namespace {

constexpr long long kMaxIndexCount = INT_MAX;

// ------------------------------------------------------------------------------------------------
// Small text helpers

inline bool isSpace(char c) {
  return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\f' || c == '\v';
}

bool iequals(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (std::tolower(static_cast<unsigned char>(a[i])) != std::tolower(static_cast<unsigned char>(b[i])))
      return false;
  return true;
}

bool istartsWith(std::string_view s, std::string_view prefix) {
  return s.size() >= prefix.size() && iequals(s.substr(0, prefix.size()), prefix);
}

std::string lower(std::string_view s) {
  std::string r(s);
  for (char& c : r) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return r;
}

/// A token as it may be shown in a message: at most 40 characters, non-printable bytes as '?'.
std::string shown(std::string_view s) {
  std::string r;
  const std::size_t n = std::min<std::size_t>(s.size(), 40);
  for (std::size_t i = 0; i < n; ++i) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    r += (c >= 32 && c < 127) ? static_cast<char>(c) : '?';
  }
  if (s.size() > n) r += "...";
  return "'" + r + "'";
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && isSpace(s.front())) s.remove_prefix(1);
  while (!s.empty() && isSpace(s.back())) s.remove_suffix(1);
  return s;
}

void splitWords(std::string_view line, std::vector<std::string_view>& out) {
  out.clear();
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && isSpace(line[i])) ++i;
    const std::size_t b = i;
    while (i < line.size() && !isSpace(line[i])) ++i;
    if (i > b) out.push_back(line.substr(b, i - b));
  }
}

bool parseInt(std::string_view s, long long& v) {
  if (s.empty()) return false;
  const char* b = s.data();
  const char* e = b + s.size();
  if (*b == '+') ++b;
  const auto r = std::from_chars(b, e, v);
  return r.ec == std::errc() && r.ptr == e;
}

bool finite3(double x, double y, double z) { return std::isfinite(x) && std::isfinite(y) && std::isfinite(z); }

Eigen::MatrixX3d toMatrix(const std::vector<double>& xyz) {
  const Eigen::Index n = static_cast<Eigen::Index>(xyz.size() / 3);
  Eigen::MatrixX3d m(n, 3);
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index k = 0; k < 3; ++k) m(i, k) = xyz[static_cast<std::size_t>(3 * i + k)];
  return m;
}

// ------------------------------------------------------------------------------------------------
// The file content and error reporting

class Source {
 public:
  Source(const std::string& name, std::string_view data) : name_(name), data_(data) {}
  std::string_view data() const { return data_; }
  std::size_t size() const { return data_.size(); }
  const std::string& name() const { return name_; }

  std::size_t lineAt(std::size_t offset) const {
    offset = std::min(offset, data_.size());
    if (offset == data_.size() && offset > 0 && data_[offset - 1] == '\n') --offset;  // end of file: last line
    return 1 + static_cast<std::size_t>(std::count(data_.begin(), data_.begin() + static_cast<std::ptrdiff_t>(offset), '\n'));
  }
  template <typename... A>
  [[noreturn]] void failAt(std::size_t offset, const A&... a) const {  // line of a byte offset
    CARPUS_THROW_INPUT(name_, ": line ", lineAt(offset), ": ", a...);
  }
  template <typename... A>
  [[noreturn]] void failLine(std::size_t line, const A&... a) const {
    CARPUS_THROW_INPUT(name_, ": line ", line, ": ", a...);
  }
  template <typename... A>
  [[noreturn]] void failByte(std::size_t offset, const A&... a) const {
    CARPUS_THROW_INPUT(name_, ": byte ", offset, ": ", a...);
  }
  template <typename... A>
  [[noreturn]] void fail(const A&... a) const {
    CARPUS_THROW_INPUT(name_, ": ", a...);
  }

 private:
  const std::string& name_;
  std::string_view data_;
};

/// Line by line over text, without the line end ("\n" or "\r\n"), counting lines from 1.
class LineReader {
 public:
  explicit LineReader(std::string_view data, std::size_t pos = 0) : data_(data), pos_(pos) {}
  bool next(std::string_view& line) {
    if (pos_ >= data_.size()) return false;
    start_ = pos_;
    std::size_t e = data_.find('\n', pos_);
    if (e == std::string_view::npos) e = data_.size();
    line = data_.substr(pos_, e - pos_);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    pos_ = e + 1;
    ++lineNo_;
    return true;
  }
  std::size_t lineNo() const { return lineNo_; }     ///< number of the line returned last
  std::size_t lineStart() const { return start_; }   ///< byte offset of the line returned last
  std::size_t pos() const { return std::min(pos_, data_.size()); }

 private:
  std::string_view data_;
  std::size_t pos_;
  std::size_t start_ = 0;
  std::size_t lineNo_ = 0;
};

std::string_view stripComment(std::string_view line, char c = '#') {
  const std::size_t h = line.find(c);
  return h == std::string_view::npos ? line : line.substr(0, h);
}

// Big/little endian decoding of one value starting at p.
template <typename T>
T decode(const char* p, bool bigEndian) {
  unsigned char b[sizeof(T)];
  std::memcpy(b, p, sizeof(T));
  if (bigEndian) std::reverse(b, b + sizeof(T));  // this library runs on little-endian hosts
  T v;
  std::memcpy(&v, b, sizeof(T));
  return v;
}
static_assert(sizeof(float) == 4 && sizeof(double) == 8, "IEEE floats expected");

// ------------------------------------------------------------------------------------------------
// Common checks of parsed faces

[[noreturn]] void failFaceSize(const Source& src, std::size_t line, std::size_t face, std::size_t n) {
  src.failLine(line, "face ", face, " has ", n, " vertices (at least 3 needed)");
}

// ------------------------------------------------------------------------------------------------
// OBJ

PolygonMesh readObj(const Source& src, const MeshReadOptions& opt) {
  std::vector<double> xyz, nxyz;
  std::vector<std::vector<int>> faces;
  std::vector<std::size_t> faceLine;
  std::vector<long long> cornerNormal;  // per face corner, while every corner has one
  bool allCornersHaveNormals = true;
  std::vector<std::string_view> tok;
  LineReader lines(src.data());
  std::string_view line;
  while (lines.next(line)) {
    splitWords(stripComment(line), tok);
    if (tok.empty()) continue;
    const std::size_t ln = lines.lineNo();
    if (tok[0] == "v" || tok[0] == "vn") {
      const bool isNormal = tok[0] == "vn";
      if (tok.size() < 4)
        src.failLine(ln, isNormal ? "normal" : "vertex", " needs 3 coordinates (x y z), found ", tok.size() - 1);
      double c[3];
      for (int k = 0; k < 3; ++k)
        if (!parseDouble(tok[static_cast<std::size_t>(k + 1)], c[k]))
          src.failLine(ln, shown(tok[static_cast<std::size_t>(k + 1)]), " is not a number");
      std::vector<double>& dst = isNormal ? nxyz : xyz;
      if (!finite3(c[0], c[1], c[2]))
        src.failLine(ln, isNormal ? "normal " : "vertex ", dst.size() / 3, " has a non-finite coordinate");
      if (dst.size() / 3 >= static_cast<std::size_t>(kMaxIndexCount)) src.failLine(ln, "too many vertices");
      dst.insert(dst.end(), c, c + 3);
    } else if (tok[0] == "f" || tok[0] == "fo") {
      const std::size_t faceNo = faces.size();
      if (tok.size() < 4) failFaceSize(src, ln, faceNo, tok.size() - 1);
      std::vector<int> f;
      f.reserve(tok.size() - 1);
      const long long nv = static_cast<long long>(xyz.size() / 3);
      const long long nn = static_cast<long long>(nxyz.size() / 3);
      for (std::size_t t = 1; t < tok.size(); ++t) {
        const std::string_view corner = tok[t];
        const std::size_t s1 = corner.find('/');
        const std::string_view vs = corner.substr(0, s1);
        long long vi = 0;
        if (!parseInt(vs, vi)) src.failLine(ln, "face ", faceNo, ": ", shown(corner), " is not a vertex index");
        if (vi == 0) src.failLine(ln, "face ", faceNo, " has vertex index 0 (OBJ indices start at 1)");
        if (vi < 0) {
          if (-vi > nv)
            src.failLine(ln, "face ", faceNo, " has relative vertex index ", vi, " but only ", nv,
                         " vertices precede it");
          vi = nv + vi;
        } else {
          vi -= 1;
          if (vi >= kMaxIndexCount) src.failLine(ln, "face ", faceNo, " has vertex index ", vi + 1, ", too large");
        }
        f.push_back(static_cast<int>(vi));
        // normal index: after the second '/'
        long long ni = -1;
        if (s1 != std::string_view::npos) {
          const std::size_t s2 = corner.find('/', s1 + 1);
          if (s2 != std::string_view::npos && s2 + 1 < corner.size()) {
            long long n = 0;
            if (!parseInt(corner.substr(s2 + 1), n) || n == 0)
              src.failLine(ln, "face ", faceNo, ": ", shown(corner), " has an invalid normal index");
            ni = n < 0 ? nn + n : n - 1;
            if (ni < 0) src.failLine(ln, "face ", faceNo, " has relative normal index ", n, " but only ", nn, " normals precede it");
          }
        }
        if (ni < 0) allCornersHaveNormals = false;
        if (allCornersHaveNormals) cornerNormal.push_back(ni);
      }
      faces.push_back(std::move(f));
      faceLine.push_back(ln);
    }
    // every other record (vt, g, o, s, l, p, usemtl, mtllib, ...) is ignored
  }
  const long long nv = static_cast<long long>(xyz.size() / 3);
  for (std::size_t i = 0; i < faces.size(); ++i)
    for (int v : faces[i])
      if (v >= nv)
        src.failLine(faceLine[i], "face ", i, " has vertex index ", v + 1, " but the file has ", nv, " vertices");
  PolygonMesh mesh;
  mesh.vertices = toMatrix(xyz);
  mesh.faces = std::move(faces);
  if (opt.readVertexData && allCornersHaveNormals && !nxyz.empty() && nv > 0) {
    // one normal per vertex when every corner of a vertex uses the same normal values
    const long long nn = static_cast<long long>(nxyz.size() / 3);
    std::vector<long long> vertexNormal(static_cast<std::size_t>(nv), -1);
    bool consistent = true;
    std::size_t c = 0;
    for (const auto& f : mesh.faces) {
      for (int v : f) {
        const long long ni = cornerNormal[c++];
        if (ni >= nn) {
          consistent = false;
          break;
        }
        long long& cur = vertexNormal[static_cast<std::size_t>(v)];
        if (cur < 0) {
          cur = ni;
        } else if (cur != ni) {
          for (int k = 0; k < 3; ++k)
            if (nxyz[static_cast<std::size_t>(3 * cur + k)] != nxyz[static_cast<std::size_t>(3 * ni + k)]) consistent = false;
        }
      }
      if (!consistent) break;
    }
    if (consistent && std::find(vertexNormal.begin(), vertexNormal.end(), -1) == vertexNormal.end()) {
      mesh.normals.resize(nv, 3);
      for (long long v = 0; v < nv; ++v)
        for (int k = 0; k < 3; ++k)
          mesh.normals(v, k) = nxyz[static_cast<std::size_t>(3 * vertexNormal[static_cast<std::size_t>(v)] + k)];
    }
  }
  return mesh;
}

// ------------------------------------------------------------------------------------------------
// OFF

PolygonMesh readOff(const Source& src, const MeshReadOptions& opt) {
  LineReader lines(src.data());
  std::string_view line;
  std::vector<std::string_view> tok;
  auto nextContent = [&]() -> bool {  // next line with tokens (comments stripped) into tok
    while (lines.next(line)) {
      splitWords(stripComment(line), tok);
      if (!tok.empty()) return true;
    }
    return false;
  };
  if (!nextContent()) src.fail("empty file (expected an OFF header)");
  const std::string_view kw = tok[0];
  if (kw.size() < 3 || kw.substr(kw.size() - 3) != "OFF")
    src.failLine(lines.lineNo(), "expected the header keyword OFF, found ", shown(kw));
  const std::string_view prefix = kw.substr(0, kw.size() - 3);
  if (prefix.find_first_not_of("STCN") != std::string_view::npos)
    src.failLine(lines.lineNo(), "unsupported OFF variant ", shown(kw), " (only 3D [ST][C][N]OFF)");
  const bool hasNormals = prefix.find('N') != std::string_view::npos;
  std::size_t first = 1;
  if (tok.size() > 1 && tok[1] == "BINARY") src.failLine(lines.lineNo(), "binary OFF is not supported");
  if (tok.size() == 1) {
    if (!nextContent()) src.failLine(lines.lineNo(), "file ends before the vertex and face counts");
    first = 0;
  }
  long long nv = 0, nf = 0;
  if (tok.size() < first + 2 || !parseInt(tok[first], nv) || !parseInt(tok[first + 1], nf))
    src.failLine(lines.lineNo(), "expected the vertex and face counts (\"nv nf ne\")");
  if (nv < 0 || nf < 0) src.failLine(lines.lineNo(), "negative vertex or face count (", nv, " ", nf, ")");
  // each vertex line takes >= 6 bytes ("0 0 0\n"), each face line >= 8 ("3 0 1 2\n")
  const double remaining = static_cast<double>(src.size() - lines.pos());
  // (far too large counts are rejected here; a slightly short file gets a precise message below)
  if (6.0 * static_cast<double>(nv) + 8.0 * static_cast<double>(nf) > 2.0 * remaining + 64.0)
    src.failLine(lines.lineNo(), "header says ", nv, " vertices and ", nf, " faces but only ",
                 src.size() - lines.pos(), " bytes follow");
  std::vector<double> xyz, nxyz;
  xyz.reserve(static_cast<std::size_t>(3 * nv));
  for (long long i = 0; i < nv; ++i) {
    if (!nextContent()) src.failLine(lines.lineNo(), "file ends after ", i, " of ", nv, " vertices");
    if (tok.size() < 3) src.failLine(lines.lineNo(), "vertex ", i, " needs 3 coordinates, found ", tok.size());
    double c[6];
    const int nc = hasNormals && opt.readVertexData && tok.size() >= 6 ? 6 : 3;
    for (int k = 0; k < nc; ++k)
      if (!parseDouble(tok[static_cast<std::size_t>(k)], c[k]))
        src.failLine(lines.lineNo(), "vertex ", i, ": ", shown(tok[static_cast<std::size_t>(k)]), " is not a number");
    if (!finite3(c[0], c[1], c[2])) src.failLine(lines.lineNo(), "vertex ", i, " has a non-finite coordinate");
    xyz.insert(xyz.end(), c, c + 3);
    if (nc == 6) nxyz.insert(nxyz.end(), c + 3, c + 6);
  }
  std::vector<std::vector<int>> faces;
  faces.reserve(static_cast<std::size_t>(nf));
  for (long long i = 0; i < nf; ++i) {
    if (!nextContent()) src.failLine(lines.lineNo(), "file ends after ", i, " of ", nf, " faces");
    const std::size_t ln = lines.lineNo();
    long long k = 0;
    if (!parseInt(tok[0], k)) src.failLine(ln, "face ", i, ": ", shown(tok[0]), " is not a vertex count");
    if (k < 3) src.failLine(ln, "face ", i, " has ", k, " vertices (at least 3 needed)");
    if (static_cast<long long>(tok.size()) - 1 < k)
      src.failLine(ln, "face ", i, " declares ", k, " vertices but the line has ", tok.size() - 1, " indices");
    std::vector<int> f(static_cast<std::size_t>(k));
    for (long long j = 0; j < k; ++j) {
      long long v = 0;
      if (!parseInt(tok[static_cast<std::size_t>(j + 1)], v))
        src.failLine(ln, "face ", i, ": ", shown(tok[static_cast<std::size_t>(j + 1)]), " is not a vertex index");
      if (v < 0) src.failLine(ln, "face ", i, " has negative vertex index ", v);
      if (v >= nv) src.failLine(ln, "face ", i, " has vertex index ", v, " but the file has ", nv, " vertices");
      f[static_cast<std::size_t>(j)] = static_cast<int>(v);
    }
    faces.push_back(std::move(f));
  }
  PolygonMesh mesh;
  mesh.vertices = toMatrix(xyz);
  mesh.faces = std::move(faces);
  if (!nxyz.empty() && nxyz.size() == xyz.size()) mesh.normals = toMatrix(nxyz);
  return mesh;
}

// ------------------------------------------------------------------------------------------------
// PLY

enum class PlyType { Int8, UInt8, Int16, UInt16, Int32, UInt32, Float32, Float64 };

bool plyType(std::string_view s, PlyType& t) {
  static const std::pair<const char*, PlyType> names[] = {
      {"char", PlyType::Int8},     {"int8", PlyType::Int8},       {"uchar", PlyType::UInt8},
      {"uint8", PlyType::UInt8},   {"short", PlyType::Int16},     {"int16", PlyType::Int16},
      {"ushort", PlyType::UInt16}, {"uint16", PlyType::UInt16},   {"int", PlyType::Int32},
      {"int32", PlyType::Int32},   {"uint", PlyType::UInt32},     {"uint32", PlyType::UInt32},
      {"float", PlyType::Float32}, {"float32", PlyType::Float32}, {"double", PlyType::Float64},
      {"float64", PlyType::Float64}};
  for (const auto& [n, ty] : names)
    if (s == n) {
      t = ty;
      return true;
    }
  return false;
}

std::size_t plySize(PlyType t) {
  switch (t) {
    case PlyType::Int8: case PlyType::UInt8: return 1;
    case PlyType::Int16: case PlyType::UInt16: return 2;
    case PlyType::Int32: case PlyType::UInt32: case PlyType::Float32: return 4;
    case PlyType::Float64: return 8;
  }
  return 1;
}

bool plyIsFloat(PlyType t) { return t == PlyType::Float32 || t == PlyType::Float64; }

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::Float32;
  bool isList = false;
  PlyType countType = PlyType::UInt8;
};

struct PlyElement {
  std::string name;
  long long count = 0;
  std::vector<PlyProperty> props;
  std::size_t line = 0;
};

class PlyReader {
 public:
  PlyReader(const Source& src, const MeshReadOptions& opt) : src_(src), opt_(opt) {}

  PolygonMesh read() {
    parseHeader();
    return readBody();
  }

 private:
  enum class Format { Ascii, BinaryLE, BinaryBE };

  void parseHeader() {
    LineReader lines(src_.data());
    std::string_view line;
    std::vector<std::string_view> tok;
    if (!lines.next(line) || trim(line) != "ply") src_.failLine(1, "not a PLY file (first line must be 'ply')");
    bool haveFormat = false, ended = false;
    while (lines.next(line)) {
      splitWords(line, tok);
      const std::size_t ln = lines.lineNo();
      if (tok.empty()) continue;
      if (tok[0] == "comment" || tok[0] == "obj_info") continue;
      if (tok[0] == "end_header") {
        ended = true;
        break;
      }
      if (tok[0] == "format") {
        if (tok.size() < 2) src_.failLine(ln, "format line without a format");
        if (tok[1] == "ascii") format_ = Format::Ascii;
        else if (tok[1] == "binary_little_endian") format_ = Format::BinaryLE;
        else if (tok[1] == "binary_big_endian") format_ = Format::BinaryBE;
        else src_.failLine(ln, "unknown PLY format ", shown(tok[1]));
        haveFormat = true;
      } else if (tok[0] == "element") {
        long long n = 0;
        if (tok.size() < 3 || !parseInt(tok[2], n)) src_.failLine(ln, "expected 'element <name> <count>'");
        if (n < 0) src_.failLine(ln, "element ", tok[1], " has a negative count ", n);
        if (n > kMaxIndexCount) src_.failLine(ln, "element ", tok[1], " count ", n, " is too large");
        PlyElement e;
        e.name = std::string(tok[1]);
        e.count = n;
        e.line = ln;
        elements_.push_back(std::move(e));
      } else if (tok[0] == "property") {
        if (elements_.empty()) src_.failLine(ln, "property before any element");
        PlyProperty p;
        if (tok.size() >= 2 && tok[1] == "list") {
          if (tok.size() < 5) src_.failLine(ln, "expected 'property list <count type> <item type> <name>'");
          if (!plyType(tok[2], p.countType)) src_.failLine(ln, "unknown property type ", shown(tok[2]));
          if (!plyType(tok[3], p.type)) src_.failLine(ln, "unknown property type ", shown(tok[3]));
          if (plyIsFloat(p.countType)) src_.failLine(ln, "list count type must be an integer type");
          p.isList = true;
          p.name = std::string(tok[4]);
        } else {
          if (tok.size() < 3) src_.failLine(ln, "expected 'property <type> <name>'");
          if (!plyType(tok[1], p.type)) src_.failLine(ln, "unknown property type ", shown(tok[1]));
          p.name = std::string(tok[2]);
        }
        elements_.back().props.push_back(std::move(p));
      } else {
        src_.failLine(ln, "unknown PLY header keyword ", shown(tok[0]));
      }
    }
    if (!ended) src_.fail("file ends inside the header (no end_header line)");
    if (!haveFormat) src_.fail("the header has no format line");
    bodyStart_ = lines.pos();
    headerEndLine_ = lines.lineNo();
  }

  // --- value access, ASCII or binary -----------------------------------------------------------

  [[noreturn]] void failHere(const std::string& msg) const {
    if (format_ == Format::Ascii) src_.failAt(pos_, msg);
    src_.failByte(pos_, msg);
  }

  std::string where(const PlyElement& e, long long i) const {
    return detail::concat("element '", e.name, "' (", e.name, " ", i, " of ", e.count, ")");
  }

  bool nextToken(std::string_view& tok) {
    const std::string_view d = src_.data();
    while (pos_ < d.size() && isSpace(d[pos_])) ++pos_;
    if (pos_ >= d.size()) return false;
    const std::size_t b = pos_;
    while (pos_ < d.size() && !isSpace(d[pos_])) ++pos_;
    tok = d.substr(b, pos_ - b);
    tokStart_ = b;
    return true;
  }

  double readValue(PlyType t, const PlyElement& e, long long i) {
    if (format_ == Format::Ascii) {
      std::string_view tok;
      if (!nextToken(tok)) src_.failAt(pos_, "file ends inside ", where(e, i));
      valueAt_ = tokStart_;
      double v = 0;
      if (!parseDouble(tok, v)) src_.failAt(tokStart_, shown(tok), " is not a number (in ", where(e, i), ")");
      if (!plyIsFloat(t) && v != std::floor(v))
        src_.failAt(tokStart_, shown(tok), " is not an integer (in ", where(e, i), ")");
      return v;
    }
    const std::size_t n = plySize(t);
    if (src_.size() - pos_ < n) src_.failByte(pos_, "file ends inside ", where(e, i));
    const char* p = src_.data().data() + pos_;
    valueAt_ = pos_;
    pos_ += n;
    const bool be = format_ == Format::BinaryBE;
    switch (t) {
      case PlyType::Int8: return static_cast<double>(static_cast<signed char>(*p));
      case PlyType::UInt8: return static_cast<double>(static_cast<unsigned char>(*p));
      case PlyType::Int16: return decode<std::int16_t>(p, be);
      case PlyType::UInt16: return decode<std::uint16_t>(p, be);
      case PlyType::Int32: return decode<std::int32_t>(p, be);
      case PlyType::UInt32: return decode<std::uint32_t>(p, be);
      case PlyType::Float32: return static_cast<double>(decode<float>(p, be));
      case PlyType::Float64: return decode<double>(p, be);
    }
    return 0;
  }

  std::size_t valueStart() const { return valueAt_; }  ///< where the value read last starts

  // --- body ------------------------------------------------------------------------------------

  PolygonMesh readBody() {
    const PlyElement* vertexEl = nullptr;
    const PlyElement* faceEl = nullptr;
    for (const auto& e : elements_) {
      if (e.name == "vertex" && !vertexEl) vertexEl = &e;
      if (e.name == "face" && !faceEl) faceEl = &e;
    }
    if (!vertexEl) src_.fail("the header has no 'vertex' element");
    int ix = -1, iy = -1, iz = -1, inx = -1, iny = -1, inz = -1;
    std::vector<int> scalarProp(vertexEl->props.size(), -1);
    std::vector<VertexScalar> scalars;
    for (std::size_t k = 0; k < vertexEl->props.size(); ++k) {
      const PlyProperty& p = vertexEl->props[k];
      const int ki = static_cast<int>(k);
      if (p.isList) continue;
      if (p.name == "x") ix = ki;
      else if (p.name == "y") iy = ki;
      else if (p.name == "z") iz = ki;
      else if (p.name == "nx") inx = ki;
      else if (p.name == "ny") iny = ki;
      else if (p.name == "nz") inz = ki;
      else if (plyIsFloat(p.type) && opt_.readVertexData) {
        scalarProp[k] = static_cast<int>(scalars.size());
        scalars.push_back({p.name, Eigen::VectorXd(vertexEl->count)});
      }
    }
    if (ix < 0 || iy < 0 || iz < 0)
      src_.failLine(vertexEl->line, "the vertex element lacks a scalar x, y or z property");
    const bool normals = opt_.readVertexData && inx >= 0 && iny >= 0 && inz >= 0;
    int faceList = -1;
    if (faceEl) {
      int lists = 0, anyList = -1;
      for (std::size_t k = 0; k < faceEl->props.size(); ++k) {
        const PlyProperty& p = faceEl->props[k];
        if (!p.isList) continue;
        ++lists;
        anyList = static_cast<int>(k);
        if (p.name == "vertex_indices" || p.name == "vertex_index") faceList = static_cast<int>(k);
      }
      if (faceList < 0 && lists == 1) faceList = anyList;
      if (faceList < 0 && faceEl->count > 0)
        src_.failLine(faceEl->line, "the face element has no 'vertex_indices' list property");
      if (faceList >= 0 && plyIsFloat(faceEl->props[static_cast<std::size_t>(faceList)].type))
        src_.failLine(faceEl->line, "face vertex indices must have an integer type");
    }
    // Sanity of the counts against the bytes that are left (before anything is allocated).
    const bool ascii = format_ == Format::Ascii;
    double minBytes = 0;
    for (const auto& e : elements_) {
      double per = 0;
      for (std::size_t k = 0; k < e.props.size(); ++k) {
        const PlyProperty& p = e.props[k];
        double b = ascii ? 2.0 : static_cast<double>(plySize(p.isList ? p.countType : p.type));
        if (p.isList && &e == faceEl && static_cast<int>(k) == faceList)
          b += 3.0 * (ascii ? 2.0 : static_cast<double>(plySize(p.type)));
        per += b;
      }
      minBytes += per * static_cast<double>(e.count);
    }
    const std::size_t left = src_.size() - bodyStart_;
    if (minBytes > 2.0 * static_cast<double>(left) + 64.0)  // slightly short files: precise message later
      src_.failLine(headerEndLine_, "the header declares ", vertexEl->count, " vertices",
                    faceEl ? detail::concat(" and ", faceEl->count, " faces") : std::string(),
                    " but only ", left, " bytes of data follow");

    const long long nv = vertexEl->count;
    std::vector<double> xyz(static_cast<std::size_t>(3 * nv));
    Eigen::MatrixX3d nrm;
    if (normals) nrm.resize(nv, 3);
    std::vector<std::vector<int>> faces;
    if (faceEl) faces.reserve(static_cast<std::size_t>(faceEl->count));
    pos_ = bodyStart_;
    for (const auto& e : elements_) {
      const bool isV = &e == vertexEl, isF = &e == faceEl;
      if (e.props.empty()) continue;
      for (long long i = 0; i < e.count; ++i) {
        std::size_t instanceStart = pos_;
        for (std::size_t k = 0; k < e.props.size(); ++k) {
          const PlyProperty& p = e.props[k];
          const int ki = static_cast<int>(k);
          if (!p.isList) {
            const double v = readValue(p.type, e, i);
            if (k == 0) instanceStart = valueStart();
            if (isV) {
              if (ki == ix) xyz[static_cast<std::size_t>(3 * i)] = v;
              else if (ki == iy) xyz[static_cast<std::size_t>(3 * i + 1)] = v;
              else if (ki == iz) xyz[static_cast<std::size_t>(3 * i + 2)] = v;
              else if (normals && ki == inx) nrm(i, 0) = v;
              else if (normals && ki == iny) nrm(i, 1) = v;
              else if (normals && ki == inz) nrm(i, 2) = v;
              else if (scalarProp[k] >= 0) scalars[static_cast<std::size_t>(scalarProp[k])].values(i) = v;
            }
            continue;
          }
          const double cv = readValue(p.countType, e, i);
          const std::size_t countAt = valueStart();
          if (k == 0) instanceStart = countAt;
          if (cv < 0) failAtValue(countAt, detail::concat(where(e, i), " has a negative list length ", cv));
          const long long n = static_cast<long long>(cv);
          const double minItem = ascii ? 2.0 : static_cast<double>(plySize(p.type));
          if (static_cast<double>(n) * minItem > static_cast<double>(src_.size() - pos_) + 1.0)
            failAtValue(countAt, detail::concat("file ends inside ", where(e, i), " (list of ", n, " items)"));
          if (isF && ki == faceList) {
            if (n < 3) failAtValue(countAt, detail::concat("face ", i, " has ", n, " vertices (at least 3 needed)"));
            std::vector<int> f(static_cast<std::size_t>(n));
            for (long long j = 0; j < n; ++j) {
              const double v = readValue(p.type, e, i);
              if (v < 0) failAtValue(valueStart(), detail::concat("face ", i, " has negative vertex index ", v));
              if (v >= static_cast<double>(nv))
                failAtValue(valueStart(), detail::concat("face ", i, " has vertex index ", v,
                                                         " but the file has ", nv, " vertices"));
              f[static_cast<std::size_t>(j)] = static_cast<int>(v);
            }
            faces.push_back(std::move(f));
          } else {
            for (long long j = 0; j < n; ++j) readValue(p.type, e, i);
          }
        }
        if (isV && !finite3(xyz[static_cast<std::size_t>(3 * i)], xyz[static_cast<std::size_t>(3 * i + 1)],
                            xyz[static_cast<std::size_t>(3 * i + 2)]))
          failAtValue(instanceStart, detail::concat("vertex ", i, " has a non-finite coordinate"));
      }
    }
    PolygonMesh mesh;
    mesh.vertices = toMatrix(xyz);
    mesh.faces = std::move(faces);
    if (normals) mesh.normals = std::move(nrm);
    mesh.scalars = std::move(scalars);
    return mesh;
  }

  [[noreturn]] void failAtValue(std::size_t at, const std::string& msg) const {
    if (format_ == Format::Ascii) src_.failAt(at, msg);
    src_.failByte(at, msg);
  }

  const Source& src_;
  const MeshReadOptions& opt_;
  Format format_ = Format::Ascii;
  std::vector<PlyElement> elements_;
  std::size_t bodyStart_ = 0;
  std::size_t headerEndLine_ = 0;
  std::size_t pos_ = 0;
  std::size_t tokStart_ = 0;
  std::size_t valueAt_ = 0;
};

// ------------------------------------------------------------------------------------------------
// STL

struct PointKey {
  std::array<double, 3> p;
  bool operator==(const PointKey& o) const { return p == o.p; }
};
struct PointKeyHash {
  std::size_t operator()(const PointKey& k) const {
    std::size_t h = 1469598103934665603ULL;
    for (double d : k.p) {
      std::uint64_t b;
      std::memcpy(&b, &d, 8);
      h ^= static_cast<std::size_t>(b + 0x9e3779b97f4a7c15ULL + (h << 6) + (h >> 2));
    }
    return h;
  }
};

/// Merges exactly equal points (0.0 and -0.0 are equal) into one vertex.
class VertexMerger {
 public:
  explicit VertexMerger(std::size_t expected) { map_.reserve(expected); }
  int add(double x, double y, double z) {
    PointKey k{{x + 0.0, y + 0.0, z + 0.0}};  // -0.0 + 0.0 == +0.0
    const auto [it, inserted] = map_.try_emplace(k, static_cast<int>(xyz_.size() / 3));
    if (inserted) xyz_.insert(xyz_.end(), {k.p[0], k.p[1], k.p[2]});
    return it->second;
  }
  std::vector<double>& xyz() { return xyz_; }

 private:
  std::unordered_map<PointKey, int, PointKeyHash> map_;
  std::vector<double> xyz_;
};

PolygonMesh readStlBinary(const Source& src, std::uint32_t n) {
  VertexMerger merger(static_cast<std::size_t>(n) / 2 + 3);
  PolygonMesh mesh;
  mesh.faces.reserve(n);
  const char* d = src.data().data();
  for (std::uint32_t t = 0; t < n; ++t) {
    const std::size_t at = 84 + 50 * static_cast<std::size_t>(t);
    std::vector<int> f(3);
    for (int v = 0; v < 3; ++v) {
      const std::size_t o = at + 12 + 12 * static_cast<std::size_t>(v);
      const double x = decode<float>(d + o, false), y = decode<float>(d + o + 4, false), z = decode<float>(d + o + 8, false);
      if (!finite3(x, y, z)) src.failByte(o, "triangle ", t, " vertex ", v, " has a non-finite coordinate");
      f[static_cast<std::size_t>(v)] = merger.add(x, y, z);
    }
    mesh.faces.push_back(std::move(f));
  }
  mesh.vertices = toMatrix(merger.xyz());
  return mesh;
}

PolygonMesh readStlAscii(const Source& src) {
  const std::string_view d = src.data();
  std::size_t pos = 0, tokAt = 0;
  auto next = [&](std::string_view& tok) -> bool {
    while (pos < d.size() && isSpace(d[pos])) ++pos;
    if (pos >= d.size()) return false;
    tokAt = pos;
    while (pos < d.size() && !isSpace(d[pos])) ++pos;
    tok = d.substr(tokAt, pos - tokAt);
    return true;
  };
  auto skipLine = [&]() {
    while (pos < d.size() && d[pos] != '\n') ++pos;
  };
  auto expect = [&](std::string_view word, const char* context) {
    std::string_view tok;
    if (!next(tok)) src.failAt(pos, "file ends inside ", context, " (expected '", word, "')");
    if (!iequals(tok, word)) src.failAt(tokAt, "expected '", word, "', found ", shown(tok), " (in ", context, ")");
  };
  VertexMerger merger(1024);
  PolygonMesh mesh;
  std::string_view tok;
  if (!next(tok) || !iequals(tok, "solid")) src.failAt(tokAt, "an ASCII STL file must start with 'solid'");
  skipLine();
  std::size_t facet = 0;
  bool inSolid = true;
  while (next(tok)) {
    if (!inSolid) {
      if (!iequals(tok, "solid")) src.failAt(tokAt, "expected 'solid' or the end of the file, found ", shown(tok));
      skipLine();
      inSolid = true;
      continue;
    }
    if (iequals(tok, "endsolid")) {
      skipLine();
      inSolid = false;
      continue;
    }
    if (!iequals(tok, "facet")) src.failAt(tokAt, "expected 'facet' or 'endsolid', found ", shown(tok));
    const std::string ctx = detail::concat("facet ", facet);
    expect("normal", ctx.c_str());
    for (int k = 0; k < 3; ++k) {
      double v;
      if (!next(tok)) src.failAt(pos, "file ends inside ", ctx);
      if (!parseDouble(tok, v)) src.failAt(tokAt, shown(tok), " is not a number (in the normal of ", ctx, ")");
    }
    expect("outer", ctx.c_str());
    expect("loop", ctx.c_str());
    std::vector<int> f;
    for (;;) {
      if (!next(tok)) src.failAt(pos, "file ends inside ", ctx);
      if (iequals(tok, "endloop")) break;
      if (!iequals(tok, "vertex")) src.failAt(tokAt, "expected 'vertex' or 'endloop', found ", shown(tok), " (in ", ctx, ")");
      const std::size_t vAt = tokAt;
      double c[3];
      for (double& ci : c) {
        if (!next(tok)) src.failAt(pos, "file ends inside ", ctx);
        if (!parseDouble(tok, ci)) src.failAt(tokAt, shown(tok), " is not a number (in ", ctx, ")");
      }
      if (!finite3(c[0], c[1], c[2])) src.failAt(vAt, ctx, " vertex ", f.size(), " has a non-finite coordinate");
      f.push_back(merger.add(c[0], c[1], c[2]));
    }
    if (f.size() < 3) src.failAt(tokAt, ctx, " has ", f.size(), " vertices (at least 3 needed)");
    expect("endfacet", ctx.c_str());
    mesh.faces.push_back(std::move(f));
    ++facet;
  }
  if (inSolid) src.failAt(pos, "file ends before 'endsolid'");
  mesh.vertices = toMatrix(merger.xyz());
  return mesh;
}

PolygonMesh readStl(const Source& src) {
  const std::string_view d = src.data();
  const bool startsSolid = istartsWith(trim(d.substr(0, std::min<std::size_t>(d.size(), 80))), "solid");
  if (d.size() >= 84) {
    const std::uint32_t n = decode<std::uint32_t>(d.data() + 80, false);
    const std::size_t expected = 84 + 50 * static_cast<std::size_t>(n);
    if (expected == d.size()) return readStlBinary(src, n);
    const bool hasNul = d.substr(0, std::min<std::size_t>(d.size(), 4096)).find('\0') != std::string_view::npos;
    if (!startsSolid || hasNul)
      src.failByte(80, "binary STL header says ", n, " triangles (", expected, " bytes) but the file has ",
                   d.size(), " bytes");
  } else if (!startsSolid) {
    src.failByte(d.size(), "file is too short for a binary STL (", d.size(),
                 " bytes, at least 84 needed) and is not ASCII STL");
  }
  return readStlAscii(src);
}

// ------------------------------------------------------------------------------------------------
// VTK legacy

enum class VtkType { Bit, Int8, UInt8, Int16, UInt16, Int32, UInt32, Int64, UInt64, Float32, Float64 };

bool vtkType(std::string_view name, VtkType& t) {
  static const std::pair<const char*, VtkType> names[] = {
      {"bit", VtkType::Bit},
      {"char", VtkType::Int8},           {"signed_char", VtkType::Int8},     {"vtktypeint8", VtkType::Int8},
      {"unsigned_char", VtkType::UInt8}, {"vtktypeuint8", VtkType::UInt8},
      {"short", VtkType::Int16},         {"vtktypeint16", VtkType::Int16},
      {"unsigned_short", VtkType::UInt16}, {"vtktypeuint16", VtkType::UInt16},
      {"int", VtkType::Int32},           {"vtktypeint32", VtkType::Int32},
      {"unsigned_int", VtkType::UInt32}, {"vtktypeuint32", VtkType::UInt32},
      {"long", VtkType::Int64},          {"vtktypeint64", VtkType::Int64},   {"vtkidtype", VtkType::Int64},
      {"long_long", VtkType::Int64},     {"unsigned_long", VtkType::UInt64}, {"vtktypeuint64", VtkType::UInt64},
      {"unsigned_long_long", VtkType::UInt64},
      {"float", VtkType::Float32},       {"vtktypefloat32", VtkType::Float32},
      {"double", VtkType::Float64},      {"vtktypefloat64", VtkType::Float64}};
  const std::string l = lower(name);
  for (const auto& [n, ty] : names)
    if (l == n) {
      t = ty;
      return true;
    }
  return false;
}

std::size_t vtkSize(VtkType t) {
  switch (t) {
    case VtkType::Bit: return 0;
    case VtkType::Int8: case VtkType::UInt8: return 1;
    case VtkType::Int16: case VtkType::UInt16: return 2;
    case VtkType::Int32: case VtkType::UInt32: case VtkType::Float32: return 4;
    case VtkType::Int64: case VtkType::UInt64: case VtkType::Float64: return 8;
  }
  return 1;
}

const char* vtkTypeWord(VtkType t) {
  switch (t) {
    case VtkType::Bit: return "bits";
    case VtkType::Int8: return "chars";
    case VtkType::UInt8: return "unsigned chars";
    case VtkType::Int16: return "shorts";
    case VtkType::UInt16: return "unsigned shorts";
    case VtkType::Int32: return "32-bit ints";
    case VtkType::UInt32: return "unsigned 32-bit ints";
    case VtkType::Int64: return "64-bit ints";
    case VtkType::UInt64: return "unsigned 64-bit ints";
    case VtkType::Float32: return "floats";
    case VtkType::Float64: return "doubles";
  }
  return "values";
}

class VtkReader {
 public:
  VtkReader(const Source& src, const MeshReadOptions& opt) : src_(src), opt_(opt), d_(src.data()) {}

  PolygonMesh read() {
    readHeader();
    std::vector<std::string_view> tok;
    enum class Section { Geometry, PointData, CellData } section = Section::Geometry;
    long long attrCount = 0;
    while (nextLine(tok)) {
      const std::string kw = lower(tok[0]);
      if (kw == "points") {
        readPoints(tok);
      } else if (kw == "polygons" || kw == "triangle_strips" || kw == "vertices" || kw == "lines") {
        readCells(kw, tok);
      } else if (kw == "point_data" || kw == "cell_data") {
        attrCount = countArg(tok, 1, "the number of values");
        section = kw == "point_data" ? Section::PointData : Section::CellData;
        if (section == Section::PointData && nPoints_ >= 0 && attrCount != nPoints_)
          failLineOf(lineStart_, "POINT_DATA ", attrCount, " does not match POINTS ", nPoints_);
      } else if (kw == "field") {
        readField(tok, section == Section::PointData ? attrCount : -1);
      } else if (kw == "metadata") {
        skipMetadata();
      } else if (section != Section::Geometry) {
        readAttribute(kw, tok, attrCount, section == Section::PointData);
      } else if (kw == "dataset") {
        failLineOf(lineStart_, "a second DATASET line");
      } else {
        failLineOf(lineStart_, "unknown or misplaced keyword ", shown(tok[0]));
      }
    }
    if (nPoints_ < 0) src_.fail("the file has no POINTS");
    for (const auto& b : blocks_) checkCellIndices(b);
    PolygonMesh mesh;
    mesh.vertices = toMatrix(points_);
    mesh.faces = std::move(faces_);
    if (normals_.rows() == nPoints_ && nPoints_ > 0) mesh.normals = std::move(normals_);
    mesh.scalars = std::move(scalars_);
    return mesh;
  }

 private:
  struct CellBlock {
    std::string keyword;
    std::size_t offset;
    std::size_t firstFace, endFace;
  };

  // --- lines and locations ---------------------------------------------------------------------

  template <typename... A>
  [[noreturn]] void failLineOf(std::size_t offset, const A&... a) const { src_.failAt(offset, a...); }

  /// Location of offset: "line N" in ASCII, "byte N" in binary data.
  template <typename... A>
  [[noreturn]] void failData(std::size_t offset, const A&... a) const {
    if (binary_) src_.failByte(offset, a...);
    src_.failAt(offset, a...);
  }

  /// A raw line (may be empty) from pos_; false at the end of the file.
  bool rawLine(std::string_view& line) {
    if (pos_ >= d_.size()) return false;
    lineStart_ = pos_;
    std::size_t e = d_.find('\n', pos_);
    if (e == std::string_view::npos) e = d_.size();
    line = d_.substr(pos_, e - pos_);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    pos_ = std::min(e + 1, d_.size());
    return true;
  }

  /// The next non-blank line split into words; pos_ ends right after its newline.
  bool nextLine(std::vector<std::string_view>& tok) {
    std::string_view line;
    while (rawLine(line)) {
      splitWords(line, tok);
      if (!tok.empty()) return true;
    }
    return false;
  }

  void expectLine(std::vector<std::string_view>& tok, const char* keyword, const char* context) {
    if (!nextLine(tok)) src_.failAt(pos_, "file ends inside ", context, " (expected ", keyword, ")");
    if (!iequals(tok[0], keyword))
      src_.failAt(lineStart_, "expected ", keyword, " in ", context, ", found ", shown(tok[0]));
  }

  long long countArg(const std::vector<std::string_view>& tok, std::size_t i, const char* what) const {
    long long n = 0;
    if (tok.size() <= i || !parseInt(tok[i], n))
      src_.failAt(lineStart_, shown(tok[0]), " needs ", what, tok.size() > i ? ", found " + shown(tok[i]) : std::string());
    if (n < 0) src_.failAt(lineStart_, shown(tok[0]), " has a negative count ", n);
    if (n > kMaxIndexCount) src_.failAt(lineStart_, shown(tok[0]), " count ", n, " is too large");
    return n;
  }

  VtkType typeArg(const std::vector<std::string_view>& tok, std::size_t i) const {
    VtkType t;
    if (tok.size() <= i) src_.failAt(lineStart_, shown(tok[0]), " needs a data type");
    if (!vtkType(tok[i], t)) src_.failAt(lineStart_, "unsupported data type ", shown(tok[i]), " in ", shown(tok[0]));
    return t;
  }

  // --- header ----------------------------------------------------------------------------------

  void readHeader() {
    std::string_view line;
    if (!rawLine(line) || !istartsWith(line, "# vtk DataFile Version"))
      src_.failLine(1, "not a legacy VTK file (the first line must be '# vtk DataFile Version x.y')");
    const std::string_view ver = trim(line.substr(22));
    long long major = 0;
    const std::size_t dot = ver.find('.');
    if (!parseInt(ver.substr(0, dot), major)) src_.failLine(1, "cannot read the version ", shown(ver));
    major_ = static_cast<int>(std::clamp<long long>(major, 0, 100));
    if (!rawLine(line)) src_.failLine(1, "file ends after the first line (expected a title line)");
    std::vector<std::string_view> tok;
    if (!nextLine(tok)) src_.failAt(pos_, "file ends before ASCII or BINARY");
    if (iequals(tok[0], "ascii")) binary_ = false;
    else if (iequals(tok[0], "binary")) binary_ = true;
    else src_.failAt(lineStart_, "expected ASCII or BINARY, found ", shown(tok[0]));
    if (!nextLine(tok)) src_.failAt(pos_, "file ends before DATASET");
    if (!iequals(tok[0], "dataset")) src_.failAt(lineStart_, "expected DATASET, found ", shown(tok[0]));
    if (tok.size() < 2 || !iequals(tok[1], "polydata"))
      src_.failAt(lineStart_, "only DATASET POLYDATA is supported, found DATASET ",
                  tok.size() > 1 ? shown(tok[1]) : std::string("(nothing)"));
  }

  // --- numbers ---------------------------------------------------------------------------------

  /// Reads `count` values of type t from pos_ into out (when not null); `what` names the block.
  void readValues(long long count, VtkType t, const std::string& what, std::vector<double>* outD,
                  std::vector<long long>* outI) {
    if (outD) outD->clear();
    if (outI) outI->clear();
    const std::size_t left = d_.size() - pos_;
    if (binary_) {
      const std::size_t sz = vtkSize(t);
      const bool tooMany = t != VtkType::Bit && static_cast<std::size_t>(count) > left / sz;  // no overflow
      const std::size_t bytes = t == VtkType::Bit ? static_cast<std::size_t>((count + 7) / 8)
                                                  : tooMany ? 0 : static_cast<std::size_t>(count) * sz;
      if (tooMany || bytes > left)
        src_.failByte(d_.size(), "file ends inside ", what, " (expected ", count, " ", vtkTypeWord(t),
                      " from byte ", pos_, ", only ", left, " bytes follow)");
      if (t == VtkType::Bit) {
        if (outD || outI) src_.failByte(pos_, "bit arrays are not supported for ", what);
        pos_ += bytes;
        return;
      }
      if (outD) outD->resize(static_cast<std::size_t>(count));
      if (outI) outI->resize(static_cast<std::size_t>(count));
      const char* p = d_.data() + pos_;
      for (long long i = 0; i < count && (outD || outI); ++i, p += sz) {
        double v = 0;
        long long iv = 0;
        switch (t) {
          case VtkType::Int8: iv = static_cast<signed char>(*p); break;
          case VtkType::UInt8: iv = static_cast<unsigned char>(*p); break;
          case VtkType::Int16: iv = decode<std::int16_t>(p, true); break;
          case VtkType::UInt16: iv = decode<std::uint16_t>(p, true); break;
          case VtkType::Int32: iv = decode<std::int32_t>(p, true); break;
          case VtkType::UInt32: iv = decode<std::uint32_t>(p, true); break;
          case VtkType::Int64: iv = decode<std::int64_t>(p, true); break;
          case VtkType::UInt64: {
            const std::uint64_t u = decode<std::uint64_t>(p, true);
            iv = u > static_cast<std::uint64_t>(LLONG_MAX) ? LLONG_MAX : static_cast<long long>(u);
            break;
          }
          case VtkType::Float32: v = static_cast<double>(decode<float>(p, true)); break;
          case VtkType::Float64: v = decode<double>(p, true); break;
          case VtkType::Bit: break;
        }
        const bool isFloat = t == VtkType::Float32 || t == VtkType::Float64;
        if (outD) (*outD)[static_cast<std::size_t>(i)] = isFloat ? v : static_cast<double>(iv);
        if (outI) {
          if (isFloat) {
            if (!(v == std::floor(v)) || std::abs(v) > 9e18)
              src_.failByte(static_cast<std::size_t>(p - d_.data()), what, " value ", v, " is not an integer");
            iv = static_cast<long long>(v);
          }
          (*outI)[static_cast<std::size_t>(i)] = iv;
        }
      }
      pos_ += bytes;
      return;
    }
    // ASCII: each value takes at least 2 bytes (a digit and a separator); far too large counts are
    // rejected before allocating, a slightly short block gets the precise message below
    if (static_cast<double>(count) > static_cast<double>(left) + 64.0)
      src_.failAt(pos_, "file ends inside ", what, " (expected ", count, " values but only ", left,
                  " bytes follow)");
    if (outD) outD->reserve(static_cast<std::size_t>(count));
    if (outI) outI->reserve(static_cast<std::size_t>(count));
    for (long long i = 0; i < count; ++i) {
      while (pos_ < d_.size() && isSpace(d_[pos_])) ++pos_;
      if (pos_ >= d_.size())
        src_.failAt(pos_, "file ends inside ", what, " (expected ", count, " values, found ", i, ")");
      const std::size_t b = pos_;
      while (pos_ < d_.size() && !isSpace(d_[pos_])) ++pos_;
      const std::string_view tk = d_.substr(b, pos_ - b);
      if (!outD && !outI) continue;
      double v = 0;
      if (!parseDouble(tk, v)) src_.failAt(b, shown(tk), " is not a number (in ", what, ")");
      if (outD) outD->push_back(v);
      if (outI) {
        if (!(v == std::floor(v)) || std::abs(v) > 9e18) src_.failAt(b, shown(tk), " is not an integer (in ", what, ")");
        outI->push_back(static_cast<long long>(v));
      }
    }
  }

  // --- geometry --------------------------------------------------------------------------------

  void readPoints(const std::vector<std::string_view>& tok) {
    if (nPoints_ >= 0) failLineOf(lineStart_, "a second POINTS section");
    const long long n = countArg(tok, 1, "the number of points");
    const VtkType t = typeArg(tok, 2);
    if (t == VtkType::Bit) failLineOf(lineStart_, "POINTS of type bit are not supported");
    const std::size_t start = pos_;
    readValues(3 * n, t, "POINTS", &points_, nullptr);
    for (long long i = 0; i < n; ++i) {
      const std::size_t k = static_cast<std::size_t>(3 * i);
      if (!finite3(points_[k], points_[k + 1], points_[k + 2]))
        failData(binary_ ? start + k * vtkSize(t) : start, "vertex ", i, " has a non-finite coordinate");
    }
    nPoints_ = n;
  }

  void readCells(const std::string& kw, const std::vector<std::string_view>& tok) {
    const std::size_t keywordAt = lineStart_;
    const std::string KW = tok[0].size() ? std::string(tok[0]) : kw;
    const long long a = countArg(tok, 1, "two counts");
    const long long b = countArg(tok, 2, "two counts");
    // VTK >= 5: OFFSETS and CONNECTIVITY arrays follow; before: "n i0 .. in-1" per cell
    std::size_t peek = pos_;
    if (!binary_)
      while (peek < d_.size() && isSpace(d_[peek])) ++peek;
    const bool modern = istartsWith(d_.substr(peek), "OFFSETS");
    std::vector<std::vector<long long>> cells;
    const bool keep = kw == "polygons" || kw == "triangle_strips";
    std::vector<long long> conn, offsets;
    std::size_t dataAt = pos_;
    if (modern) {
      std::vector<std::string_view> t2;
      expectLine(t2, "OFFSETS", KW.c_str());
      const VtkType ot = typeArg(t2, 1);
      const std::size_t offAt = pos_;
      readValues(a, ot, KW + " OFFSETS", nullptr, &offsets);
      expectLine(t2, "CONNECTIVITY", KW.c_str());
      const VtkType ct = typeArg(t2, 1);
      dataAt = pos_;
      readValues(b, ct, KW + " CONNECTIVITY", nullptr, &conn);
      if (a == 0 && b != 0) failLineOf(keywordAt, KW, " has no offsets but ", b, " connectivity entries");
      if (a > 0) {
        if (offsets[0] != 0) failData(offAt, KW, " OFFSETS must start with 0, found ", offsets[0]);
        for (long long i = 1; i < a; ++i)
          if (offsets[static_cast<std::size_t>(i)] < offsets[static_cast<std::size_t>(i - 1)])
            failData(binary_ ? offAt + static_cast<std::size_t>(i) * vtkSize(ot) : offAt, KW,
                     " OFFSETS decrease at cell ", i);
        if (offsets.back() != b)
          failData(offAt, KW, " OFFSETS end at ", offsets.back(), " but CONNECTIVITY has ", b, " entries");
      }
      if (keep)
        for (long long c = 0; c + 1 < a; ++c)
          cells.emplace_back(conn.begin() + offsets[static_cast<std::size_t>(c)],
                             conn.begin() + offsets[static_cast<std::size_t>(c + 1)]);
    } else {
      readValues(b, VtkType::Int32, KW, nullptr, &conn);
      long long j = 0, c = 0;
      while (j < b) {
        const long long k = conn[static_cast<std::size_t>(j)];
        if (k < 0 || k > b - j - 1)
          failData(binary_ ? dataAt + static_cast<std::size_t>(j) * 4 : keywordAt, KW, " cell ", c, " has ", k,
                   " points but only ", b - j - 1, " entries remain");
        if (keep) cells.emplace_back(conn.begin() + j + 1, conn.begin() + j + 1 + k);
        j += k + 1;
        ++c;
      }
      if (c != a) failLineOf(keywordAt, KW, " declares ", a, " cells but its list holds ", c);
    }
    if (!keep) return;
    CellBlock block{KW, keywordAt, faces_.size(), 0};
    const bool strips = kw == "triangle_strips";
    for (std::size_t c = 0; c < cells.size(); ++c) {
      const auto& cell = cells[c];
      if (cell.size() < 3)
        failLineOf(keywordAt, KW, " cell ", c, " has ", cell.size(), " points (at least 3 needed)");
      for (long long v : cell) {
        if (v < 0) failLineOf(keywordAt, KW, " cell ", c, " has negative point index ", v);
        if (v >= kMaxIndexCount) failLineOf(keywordAt, KW, " cell ", c, " has point index ", v, ", too large");
      }
      if (!strips) {
        faces_.emplace_back(cell.begin(), cell.end());
        continue;
      }
      for (std::size_t i = 0; i + 2 < cell.size(); ++i) {
        int p0 = static_cast<int>(cell[i]), p1 = static_cast<int>(cell[i + 1]);
        const int p2 = static_cast<int>(cell[i + 2]);
        if (i % 2 == 1) std::swap(p0, p1);
        if (p0 == p1 || p1 == p2 || p0 == p2) continue;  // degenerate (stitching) triangle
        faces_.push_back({p0, p1, p2});
      }
    }
    block.endFace = faces_.size();
    if (nPoints_ >= 0) checkCellIndices(block);
    else blocks_.push_back(block);
  }

  void checkCellIndices(const CellBlock& b) const {
    for (std::size_t f = b.firstFace; f < b.endFace; ++f)
      for (int v : faces_[f])
        if (v >= nPoints_)
          failLineOf(b.offset, b.keyword, ": face ", f - b.firstFace, " has point index ", v, " but the file has ",
                     nPoints_, " points");
  }

  // --- attributes ------------------------------------------------------------------------------

  void readAttribute(const std::string& kw, const std::vector<std::string_view>& tok, long long n, bool pointData) {
    const std::size_t at = lineStart_;
    const std::string name = tok.size() > 1 ? percentDecoded(tok[1]) : std::string();
    const std::string what = detail::concat(tok[0], " ", name);
    if (kw == "scalars") {
      const VtkType t = typeArg(tok, 2);
      long long comps = 1;
      if (tok.size() > 3 && (!parseInt(tok[3], comps) || comps < 1 || comps > 4))
        failLineOf(at, "SCALARS needs 1 to 4 components, found ", shown(tok[3]));
      std::vector<std::string_view> t2;
      expectLine(t2, "LOOKUP_TABLE", "SCALARS");
      const bool keep = pointData && comps == 1 && opt_.readVertexData && t != VtkType::Bit;
      std::vector<double> values;
      readValues(n * comps, t, what, keep ? &values : nullptr, nullptr);
      if (keep) {
        VertexScalar s{name, Eigen::VectorXd(n)};
        for (long long i = 0; i < n; ++i) s.values(i) = values[static_cast<std::size_t>(i)];
        scalars_.push_back(std::move(s));
      }
    } else if (kw == "color_scalars") {
      const long long m = countArg(tok, 2, "the number of components");
      if (m < 1 || m > 4) failLineOf(at, "COLOR_SCALARS needs 1 to 4 components, found ", m);
      readValues(n * m, binary_ ? VtkType::UInt8 : VtkType::Float32, what, nullptr, nullptr);
    } else if (kw == "lookup_table") {
      const long long size = countArg(tok, 2, "the table size");
      readValues(4 * size, binary_ ? VtkType::UInt8 : VtkType::Float32, what, nullptr, nullptr);
    } else if (kw == "vectors" || kw == "normals") {
      const VtkType t = typeArg(tok, 2);
      const bool keep = kw == "normals" && pointData && opt_.readVertexData && t != VtkType::Bit && normals_.rows() == 0;
      std::vector<double> values;
      const std::size_t start = pos_;
      readValues(3 * n, t, what, keep ? &values : nullptr, nullptr);
      if (keep) {
        normals_.resize(n, 3);
        for (long long i = 0; i < n; ++i) {
          const std::size_t k = static_cast<std::size_t>(3 * i);
          if (!finite3(values[k], values[k + 1], values[k + 2]))
            failData(binary_ ? start + k * vtkSize(t) : start, "normal ", i, " has a non-finite component");
          normals_.row(i) << values[k], values[k + 1], values[k + 2];
        }
      }
    } else if (kw == "texture_coordinates") {
      const long long dim = countArg(tok, 2, "the dimension");
      if (dim < 1 || dim > 3) failLineOf(at, "TEXTURE_COORDINATES dimension must be 1 to 3, found ", dim);
      readValues(n * dim, typeArg(tok, 3), what, nullptr, nullptr);
    } else if (kw == "tensors" || kw == "tensors6") {
      readValues(n * (kw == "tensors" ? 9 : 6), typeArg(tok, 2), what, nullptr, nullptr);
    } else if (kw == "global_ids" || kw == "pedigree_ids" || kw == "edge_flags") {
      readValues(n, typeArg(tok, 2), what, nullptr, nullptr);
    } else {
      failLineOf(at, "unknown attribute keyword ", shown(tok[0]));
    }
  }

  /// VTK writes names with %XX escapes (e.g. "dist%20mm").
  static std::string percentDecoded(std::string_view s) {
    std::string r;
    for (std::size_t i = 0; i < s.size(); ++i) {
      auto hex = [](char c) { return std::isxdigit(static_cast<unsigned char>(c)) != 0; };
      if (s[i] == '%' && i + 2 < s.size() && hex(s[i + 1]) && hex(s[i + 2])) {
        r += static_cast<char>(std::stoi(std::string(s.substr(i + 1, 2)), nullptr, 16));
        i += 2;
      } else {
        r += s[i];
      }
    }
    return r;
  }

  /// FIELD data: arrays are skipped, except that in POINT_DATA (pointCount >= 0) numeric arrays with
  /// one component per point become VertexScalars (VTK stores non-active point arrays this way).
  void readField(const std::vector<std::string_view>& tok, long long pointCount) {
    const long long arrays = countArg(tok, 2, "the number of arrays");
    std::vector<std::string_view> t;
    for (long long i = 0; i < arrays; ++i) {
      if (!nextLine(t)) src_.failAt(pos_, "file ends inside FIELD (array ", i, " of ", arrays, ")");
      if (iequals(t[0], "NULL_ARRAY")) continue;
      if (t.size() < 4) failLineOf(lineStart_, "FIELD array needs 'name components tuples type'");
      const long long comps = countArg(t, 1, "the number of components");
      const long long tuples = countArg(t, 2, "the number of tuples");
      if (iequals(t[3], "string") || iequals(t[3], "utf8_string") || iequals(t[3], "variant"))
        failLineOf(lineStart_, "FIELD array ", shown(t[0]), " has type ", t[3], ", which carpus cannot skip");
      const VtkType type = typeArg(t, 3);
      const bool keep = pointCount >= 0 && comps == 1 && tuples == pointCount && opt_.readVertexData &&
                        type != VtkType::Bit;
      std::vector<double> values;
      readValues(comps * tuples, type, detail::concat("FIELD array ", t[0]), keep ? &values : nullptr, nullptr);
      if (keep) {
        VertexScalar sc{percentDecoded(t[0]), Eigen::VectorXd(tuples)};
        for (long long k = 0; k < tuples; ++k) sc.values(k) = values[static_cast<std::size_t>(k)];
        scalars_.push_back(std::move(sc));
      }
      std::size_t peek = pos_;
      while (peek < d_.size() && isSpace(d_[peek])) ++peek;
      if (istartsWith(d_.substr(peek), "METADATA")) {
        pos_ = peek;
        nextLine(t);
        skipMetadata();
      }
    }
  }

  void skipMetadata() {  // VTK 5: METADATA lines up to an empty line
    std::string_view line;
    while (rawLine(line))
      if (trim(line).empty()) return;
  }

  const Source& src_;
  const MeshReadOptions& opt_;
  std::string_view d_;
  std::size_t pos_ = 0;
  std::size_t lineStart_ = 0;
  bool binary_ = false;
  int major_ = 0;
  long long nPoints_ = -1;
  std::vector<double> points_;
  std::vector<std::vector<int>> faces_;
  std::vector<CellBlock> blocks_;
  Eigen::MatrixX3d normals_;
  std::vector<VertexScalar> scalars_;
};

// ------------------------------------------------------------------------------------------------
// Open Inventor 2.x / VRML 1.0 ASCII

class InventorReader {
 public:
  InventorReader(const Source& src) : src_(src), d_(src.data()) {}

  PolygonMesh read() {
    LineReader lines(d_);
    std::string_view first;
    lines.next(first);
    first = trim(first);
    const bool vrml1 = istartsWith(first, "#VRML V1.0");
    const bool inventor = istartsWith(first, "#Inventor V2");
    if (istartsWith(first, "#VRML V2") || istartsWith(first, "#X3D"))
      src_.failLine(1, "VRML 2.0 / X3D is not supported (only VRML V1.0 ascii and Inventor V2.x ascii)");
    if (!vrml1 && !inventor)
      src_.failLine(1, "expected the header '#VRML V1.0 ascii' or '#Inventor V2.1 ascii', found ", shown(first));
    if (first.find("ascii") == std::string_view::npos)
      src_.failLine(1, "only ASCII files are supported, the header is ", shown(first));
    pos_ = lines.pos();
    State state;
    parseScope(0, state, false);
    PolygonMesh mesh;
    mesh.vertices = toMatrix(xyz_);
    mesh.faces = std::move(faces_);
    return mesh;
  }

 private:
  enum class Tok { End, Word, Open, Close, OpenBracket, CloseBracket, String };
  struct State {  // the Coordinate3 in effect
    long long base = 0, count = -1;
  };
  static constexpr int kMaxDepth = 500;

  Tok next(std::string_view& word) {
    for (;;) {
      while (pos_ < d_.size() && (isSpace(d_[pos_]) || d_[pos_] == ',')) ++pos_;
      if (pos_ >= d_.size()) {
        at_ = d_.size();
        return Tok::End;
      }
      if (d_[pos_] == '#') {
        while (pos_ < d_.size() && d_[pos_] != '\n') ++pos_;
        continue;
      }
      break;
    }
    at_ = pos_;
    const char c = d_[pos_];
    if (c == '{') { ++pos_; return Tok::Open; }
    if (c == '}') { ++pos_; return Tok::Close; }
    if (c == '[') { ++pos_; return Tok::OpenBracket; }
    if (c == ']') { ++pos_; return Tok::CloseBracket; }
    if (c == '"') {
      ++pos_;
      while (pos_ < d_.size() && d_[pos_] != '"') pos_ += (d_[pos_] == '\\' && pos_ + 1 < d_.size()) ? 2 : 1;
      if (pos_ >= d_.size()) src_.failAt(at_, "file ends inside a quoted string");
      ++pos_;
      word = d_.substr(at_, pos_ - at_);
      return Tok::String;
    }
    while (pos_ < d_.size() && !isSpace(d_[pos_]) &&
           (d_[pos_] == '\0' || std::strchr("{}[],#\"", d_[pos_]) == nullptr))
      ++pos_;
    word = d_.substr(at_, pos_ - at_);
    return Tok::Word;
  }

  Tok peek(std::string_view& word) {
    const std::size_t save = pos_, saveAt = at_;
    const Tok t = next(word);
    pos_ = save;
    at_ = saveAt;
    return t;
  }

  /// Node bodies and the file's top level: nested nodes "Type { ... }", field values skipped.
  void parseScope(int depth, State& state, bool inBraces) {
    if (depth > kMaxDepth) src_.failAt(at_, "nodes nested deeper than ", kMaxDepth, " levels");
    std::string_view w, w2;
    int brackets = 0;
    for (;;) {
      const Tok t = next(w);
      if (t == Tok::End) {
        if (inBraces) src_.failAt(at_, "file ends inside a node (missing '}')");
        return;
      }
      if (t == Tok::Close) {
        if (!inBraces) src_.failAt(at_, "unmatched '}'");
        return;
      }
      if (t == Tok::OpenBracket) ++brackets;
      if (t == Tok::CloseBracket) {
        if (brackets == 0) src_.failAt(at_, "unmatched ']'");
        --brackets;
      }
      if (t == Tok::Open) {  // a brace without node name: skip as an anonymous node
        State copy = state;
        parseScope(depth + 1, copy, true);
        continue;
      }
      if (t != Tok::Word) continue;
      if (w == "DEF") {  // DEF name Type { ... }: the name is irrelevant
        if (next(w2) != Tok::Word) src_.failAt(at_, "DEF needs a name");
        continue;
      }
      if (peek(w2) != Tok::Open) continue;  // a field name or value
      next(w2);
      parseNode(w, depth + 1, state);
    }
  }

  void parseNode(std::string_view type, int depth, State& state) {
    if (type == "Separator") {
      State inner = state;  // Separator restores the Coordinate3 in effect when it ends
      parseScope(depth, inner, true);
    } else if (type == "Coordinate3") {
      parseCoordinate3(depth, state);
    } else if (type == "IndexedFaceSet") {
      parseIndexedFaceSet(depth, state);
    } else {
      parseScope(depth, state, true);  // groups and unknown nodes: only nested nodes matter
    }
  }

  /// A field value: one token or a bracketed list, values separated by whitespace or commas.
  template <typename F>
  void readFieldValues(const char* field, F&& onValue) {
    std::string_view w;
    Tok t = next(w);
    if (t == Tok::Word) {
      onValue(w, at_);
      return;
    }
    if (t != Tok::OpenBracket) src_.failAt(at_, "expected a value or '[' after ", field);
    for (;;) {
      t = next(w);
      if (t == Tok::CloseBracket) return;
      if (t == Tok::End) src_.failAt(at_, "file ends inside the ", field, " list (missing ']')");
      if (t != Tok::Word) src_.failAt(at_, "unexpected ", shown(d_.substr(at_, 1)), " in the ", field, " list");
      onValue(w, at_);
    }
  }

  void parseCoordinate3(int depth, State& state) {
    std::string_view w;
    std::vector<double> pts;
    bool havePoint = false;
    for (;;) {
      const Tok t = next(w);
      if (t == Tok::End) src_.failAt(at_, "file ends inside Coordinate3 (missing '}')");
      if (t == Tok::Close) break;
      if (t == Tok::Word && w == "point") {
        havePoint = true;
        pts.clear();
        const std::size_t listAt = at_;
        readFieldValues("point", [&](std::string_view v, std::size_t vAt) {
          double x = 0;
          if (!parseDouble(v, x)) src_.failAt(vAt, shown(v), " is not a number (in Coordinate3 point)");
          if (!std::isfinite(x))
            src_.failAt(vAt, "vertex ", static_cast<long long>(xyz_.size() + pts.size()) / 3,
                        " has a non-finite coordinate");
          pts.push_back(x);
        });
        if (pts.size() % 3 != 0)
          src_.failAt(listAt, "Coordinate3 point list has ", pts.size(), " numbers, not a multiple of 3");
      } else if (t == Tok::Open) {
        State copy = state;
        parseScope(depth + 1, copy, true);
      }
    }
    if (!havePoint) return;
    if ((xyz_.size() + pts.size()) / 3 > static_cast<std::size_t>(kMaxIndexCount)) src_.failAt(at_, "too many vertices");
    state.base = static_cast<long long>(xyz_.size() / 3);
    state.count = static_cast<long long>(pts.size() / 3);
    xyz_.insert(xyz_.end(), pts.begin(), pts.end());
  }

  void parseIndexedFaceSet(int depth, const State& state) {
    std::string_view w;
    const std::size_t nodeAt = at_;
    for (;;) {
      const Tok t = next(w);
      if (t == Tok::End) src_.failAt(at_, "file ends inside IndexedFaceSet (missing '}')");
      if (t == Tok::Close) break;
      if (t == Tok::Open) {
        State copy = state;
        parseScope(depth + 1, copy, true);
        continue;
      }
      if (t != Tok::Word || w != "coordIndex") continue;
      if (state.count < 0) src_.failAt(at_, "IndexedFaceSet coordIndex before any Coordinate3");
      std::vector<int> face;
      std::size_t faceAt = at_;
      auto close = [&](std::size_t where) {
        if (face.empty()) return;
        if (face.size() < 3)
          src_.failAt(where, "face ", faces_.size(), " has ", face.size(), " vertices (at least 3 needed)");
        faces_.push_back(std::move(face));
        face.clear();
      };
      readFieldValues("coordIndex", [&](std::string_view v, std::size_t vAt) {
        long long i = 0;
        if (!parseInt(v, i)) src_.failAt(vAt, shown(v), " is not an integer (in coordIndex)");
        if (i == -1) {
          close(vAt);
          return;
        }
        if (face.empty()) faceAt = vAt;
        if (i < -1) src_.failAt(vAt, "face ", faces_.size(), " has negative vertex index ", i);
        if (i >= state.count)
          src_.failAt(vAt, "face ", faces_.size(), " has vertex index ", i, " but its Coordinate3 has ",
                      state.count, " points");
        face.push_back(static_cast<int>(state.base + i));
      });
      close(faceAt);
    }
    (void)nodeAt;
  }

  const Source& src_;
  std::string_view d_;
  std::size_t pos_ = 0;
  std::size_t at_ = 0;
  std::vector<double> xyz_;
  std::vector<std::vector<int>> faces_;
};

// ------------------------------------------------------------------------------------------------

const char* const kMeshExtensions = ".obj .off .ply .stl .vtk .iv .wrl";

}  // namespace

bool isMeshFileExtension(const std::string& path) {
  const std::string ext = lowerExtension(path);
  return ext == ".obj" || ext == ".off" || ext == ".ply" || ext == ".stl" || ext == ".vtk" || ext == ".iv" ||
         ext == ".wrl";
}

std::vector<int> boundaryVertexIndices(const PolygonMesh& mesh) {
  std::unordered_map<std::uint64_t, int> uses;
  for (const auto& f : mesh.faces)
    for (std::size_t k = 0; k < f.size(); ++k) {
      const auto a = static_cast<std::uint32_t>(f[k]), b = static_cast<std::uint32_t>(f[(k + 1) % f.size()]);
      ++uses[(static_cast<std::uint64_t>(std::min(a, b)) << 32) | std::max(a, b)];
    }
  std::vector<int> out;
  for (const auto& [key, n] : uses)
    if (n == 1) {
      out.push_back(static_cast<int>(key >> 32));
      out.push_back(static_cast<int>(key & 0xffffffffu));
    }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

PolygonMesh parseMesh(std::string_view content, const std::string& name, const MeshReadOptions& options) {
  const std::string ext = lowerExtension(name);
  if (!isMeshFileExtension(name))
    CARPUS_THROW_INPUT(name, ": unknown mesh file extension '", ext, "' (expected one of ", kMeshExtensions, ")");
  if (!std::isfinite(options.unitScale) || !(options.unitScale > 0))
    CARPUS_THROW_INPUT(name, ": MeshReadOptions::unitScale must be positive and finite, got ", options.unitScale);
  const Source src(name, content);
  PolygonMesh mesh;
  if (ext == ".obj") mesh = readObj(src, options);
  else if (ext == ".off") mesh = readOff(src, options);
  else if (ext == ".ply") mesh = PlyReader(src, options).read();
  else if (ext == ".stl") mesh = readStl(src);
  else if (ext == ".vtk") mesh = VtkReader(src, options).read();
  else mesh = InventorReader(src).read();
  if (options.unitScale != 1.0) {
    mesh.vertices *= options.unitScale;
    for (Eigen::Index i = 0; i < mesh.vertices.rows(); ++i)
      if (!mesh.vertices.row(i).allFinite())
        CARPUS_THROW_INPUT(name, ": vertex ", i, " is not finite after scaling by unitScale ", options.unitScale);
  }
  return mesh;
}

PolygonMesh readMesh(const std::string& path, const MeshReadOptions& options) {
  if (!isMeshFileExtension(path))
    CARPUS_THROW_INPUT(path, ": unknown mesh file extension '", lowerExtension(path), "' (expected one of ",
                       kMeshExtensions, ")");
  const std::string content = readWholeFile(path);
  return parseMesh(content, path, options);
}

}  // namespace carpus
