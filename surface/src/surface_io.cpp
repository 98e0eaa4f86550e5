#include "carpus/surface/surface_io.h"

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "carpus/surface/atomic_file.h"
#include "carpus/surface/error.h"
#include "file_util.h"

namespace carpus {
namespace {

constexpr const char* kMagic = "carpus-surface";
constexpr int kVersion = 1;

std::string hex(double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%a", x);
  return buf;
}

void writeRows(std::ostream& os, const double* data, Eigen::Index rows, bool rowMajor, Eigen::Index stride) {
  for (Eigen::Index r = 0; r < rows; ++r) {
    for (int c = 0; c < 3; ++c) {
      const double v = rowMajor ? data[3 * r + c] : data[c * stride + r];
      os << (c ? " " : "") << hex(v);
    }
    os << '\n';
  }
}

// Line reader with the current line number for messages.
class Lines {
 public:
  Lines(const std::string& content, const std::string& name) : in_(content), name_(name), size_(content.size()) {}
  std::size_t size() const { return size_; }

  // Next non-empty, non-comment line split into words. Throws at the end of the input.
  std::vector<std::string> next(const char* expecting) {
    std::string line;
    while (std::getline(in_, line)) {
      ++number_;
      if (!line.empty() && line.back() == '\r') line.pop_back();
      const auto first = line.find_first_not_of(" \t");
      if (first == std::string::npos || line[first] == '#') continue;
      std::istringstream ls(line);
      std::vector<std::string> words;
      std::string w;
      while (ls >> w) words.push_back(w);
      return words;
    }
    CARPUS_THROW_INPUT(name_, ": file ends after line ", number_, " (truncated); expected ", expecting);
  }
  [[noreturn]] void fail(const std::string& what) const { CARPUS_THROW_INPUT(name_, ": line ", number_, ": ", what); }

  // "keyword value..." with exactly `count` values.
  std::vector<std::string> keyword(const char* key, std::size_t count) {
    auto words = next(key);
    if (words.empty() || words[0] != key) fail(std::string("expected '") + key + "', found '" + (words.empty() ? "" : words[0]) + "'");
    if (words.size() != count + 1)
      fail(std::string("'") + key + "' needs " + std::to_string(count) + " value(s), found " + std::to_string(words.size() - 1));
    return words;
  }

  long integer(const std::string& word, long lo, long hi) const {
    char* end = nullptr;
    errno = 0;
    const long v = std::strtol(word.c_str(), &end, 10);
    if (errno || end == word.c_str() || *end != '\0') fail("'" + word + "' is not an integer");
    if (v < lo || v > hi) fail(std::to_string(v) + " is out of range [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
    return v;
  }
  double real(const std::string& word) const {
    char* end = nullptr;
    const double v = std::strtod(word.c_str(), &end);
    if (end == word.c_str() || *end != '\0') fail("'" + word + "' is not a number");
    if (!std::isfinite(v)) fail("non-finite number '" + word + "'");
    return v;
  }
  int number() const { return number_; }

 private:
  std::istringstream in_;
  std::string name_;
  int number_ = 0;
  std::size_t size_ = 0;
};

template <typename Matrix>
void readRows(Lines& L, Matrix& M, Eigen::Index rows, const char* what) {
  // Every row takes at least 6 bytes ("0 0 0\n"): reject counts the file cannot hold before allocating.
  if (static_cast<std::size_t>(rows) > L.size() / 6)
    L.fail(std::string("announces ") + std::to_string(rows) + " " + what + " rows but the file has only " +
           std::to_string(L.size()) + " bytes (truncated or corrupt)");
  M.resize(rows, 3);
  for (Eigen::Index r = 0; r < rows; ++r) {
    auto w = L.next(what);
    if (w.size() != 3) L.fail(std::string(what) + " row " + std::to_string(r) + " needs 3 numbers, found " + std::to_string(w.size()));
    for (int c = 0; c < 3; ++c) M(r, c) = L.real(w[c]);
  }
}

}  // namespace

std::string formatSurface(const ManifoldSurface& S) {
  std::ostringstream os;
  const SurfaceOptions& o = S.options();
  os << kMagic << ' ' << kVersion << '\n';
  os << "# carpus manifold surface; reals are C99 hex floats (printf %a). See docs/surface.md.\n";
  os << "levels " << o.levels << '\n';
  os << "k " << (o.k == kSmoothInfinity ? std::string("inf") : std::to_string(o.k)) << '\n';
  os << "degree " << o.degree << '\n';
  os << "grid " << o.grid << '\n';
  os << "blend " << hex(o.blendInner) << ' ' << hex(o.blendOuter) << '\n';
  os << "limit_depth " << o.limitDepth << '\n';
  os << "smoothing " << hex(o.smoothing) << '\n';
  const PolyhedronTopology& G = S.topology().generator;
  os << "generator_vertices " << G.nVertices() << '\n';
  const auto& gp = S.generatorPositions();
  writeRows(os, gp.data(), gp.rows(), false, gp.rows());
  os << "generator_faces " << G.nFaces() << '\n';
  for (const auto& f : G.faces()) {
    os << f.size();
    for (int v : f) os << ' ' << v;
    os << '\n';
  }
  const auto& mp = S.manifoldPositions();
  os << "manifold_vertices " << mp.rows() << '\n';
  writeRows(os, mp.data(), mp.rows(), false, mp.rows());
  const auto& cp = S.controlPoints();
  os << "control_points " << cp.rows() << '\n';
  writeRows(os, cp.data(), cp.rows(), true, 0);
  os << "end\n";
  return os.str();
}

void writeSurface(const std::string& path, const ManifoldSurface& S) {
  const std::string text = formatSurface(S);
  writeFileAtomically(path, [&](std::ostream& os) { os << text; });
}

ManifoldSurface parseSurface(const std::string& content, const std::string& name) {
  Lines L(content, name);
  auto head = L.next("the header 'carpus-surface 1'");
  if (head.size() != 2 || head[0] != kMagic) L.fail("not a carpus surface file (expected the header 'carpus-surface 1')");
  const long version = L.integer(head[1], 0, 1000000);
  if (version != kVersion) L.fail("unsupported surface file version " + std::to_string(version) + " (this carpus reads version 1)");
  SurfaceOptions o;
  o.levels = static_cast<int>(L.integer(L.keyword("levels", 1)[1], 1, 6));
  const std::string k = L.keyword("k", 1)[1];
  o.k = (k == "inf") ? kSmoothInfinity : static_cast<int>(L.integer(k, 1, 20));
  o.degree = static_cast<int>(L.integer(L.keyword("degree", 1)[1], 1, 9));
  o.grid = static_cast<int>(L.integer(L.keyword("grid", 1)[1], 2, 16));
  auto blend = L.keyword("blend", 2);
  o.blendInner = L.real(blend[1]);
  o.blendOuter = L.real(blend[2]);
  o.limitDepth = static_cast<int>(L.integer(L.keyword("limit_depth", 1)[1], 1, 6));
  o.smoothing = L.real(L.keyword("smoothing", 1)[1]);

  const long nGen = L.integer(L.keyword("generator_vertices", 1)[1], 1, 10000000);
  Eigen::MatrixX3d gp;
  readRows(L, gp, nGen, "generator vertex");
  const long nFaces = L.integer(L.keyword("generator_faces", 1)[1], 1, 10000000);
  if (static_cast<std::size_t>(nFaces) > L.size() / 8)
    L.fail("announces " + std::to_string(nFaces) + " generator faces but the file has only " + std::to_string(L.size()) + " bytes");
  std::vector<std::vector<int>> faces(nFaces);
  for (long f = 0; f < nFaces; ++f) {
    auto w = L.next("a generator face");
    const long n = L.integer(w[0], 3, 1000);
    if (static_cast<long>(w.size()) != n + 1)
      L.fail("generator face " + std::to_string(f) + " announces " + std::to_string(n) + " vertices but lists " + std::to_string(w.size() - 1));
    for (long i = 0; i < n; ++i) faces[f].push_back(static_cast<int>(L.integer(w[i + 1], 0, nGen - 1)));
  }
  const int facesLine = L.number();
  std::shared_ptr<const SurfaceTopology> topo;
  try {
    PolyhedronTopology gt(static_cast<int>(nGen), faces, name + ": generator");
    topo = buildSurfaceTopology(gt, o);
  } catch (const InvalidInput& e) {
    CARPUS_THROW_INPUT(name, ": generator or options up to line ", facesLine, " are invalid: ", e.what());
  }
  const long nMan = L.integer(L.keyword("manifold_vertices", 1)[1], 1, 100000000);
  if (nMan != topo->manifold.nVertices())
    L.fail("manifold_vertices " + std::to_string(nMan) + " is inconsistent: " + std::to_string(o.levels) +
           " Catmull-Clark level(s) of this generator give " + std::to_string(topo->manifold.nVertices()));
  Eigen::MatrixX3d mp;
  readRows(L, mp, nMan, "manifold vertex");
  const long nCtl = L.integer(L.keyword("control_points", 1)[1], 1, 1000000000);
  if (nCtl != topo->nControlPoints())
    L.fail("control_points " + std::to_string(nCtl) + " is inconsistent: " + std::to_string(topo->atlas.nCharts()) +
           " charts x " + std::to_string(topo->nControlPerPatch()) + " = " + std::to_string(topo->nControlPoints()));
  ControlPoints cp;
  readRows(L, cp, nCtl, "control point");
  auto end = L.next("'end'");
  if (end.size() != 1 || end[0] != "end") L.fail("expected 'end'");
  return ManifoldSurface(topo, gp, mp, cp);
}

ManifoldSurface readSurface(const std::string& path) {
  return parseSurface(detail::readWholeFile(path), path);
}

}  // namespace carpus
