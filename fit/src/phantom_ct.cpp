// CT-style sampling of a phantom (contours on parallel slices) and the phantom data writer.
#include <tbb/parallel_for.h>

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <iomanip>
#include <random>
#include <sstream>
#include <unordered_map>

#include "carpus/fit/phantom.h"
#include "carpus/surface/atomic_file.h"
#include "carpus/surface/mesh_io.h"
#include "carpus/surface/point_cloud_io.h"

namespace carpus::fit {

namespace {

constexpr double kPi = 3.14159265358979323846;

std::uint64_t splitmix(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

/// Reproducible random numbers: mt19937_64 (sequence fixed by the standard) with our own
/// conversions to uniform [0, 1) and to normal pairs (Box-Muller).
struct Random {
  std::mt19937_64 engine;
  explicit Random(std::uint64_t seed) : engine(seed) {}
  double uniform() { return static_cast<double>(engine() >> 11) * 0x1.0p-53; }
  Eigen::Vector2d normalPair() {
    const double u1 = 1.0 - uniform(), u2 = uniform();  // u1 in (0, 1]
    const double r = std::sqrt(-2.0 * std::log(u1));
    return {r * std::cos(2 * kPi * u2), r * std::sin(2 * kPi * u2)};
  }
};

double unitHash(std::uint64_t a, std::uint64_t b, std::uint64_t c) {
  return static_cast<double>(splitmix(splitmix(splitmix(a) ^ b) ^ c) >> 11) * 0x1.0p-53;
}

struct Contour {
  std::vector<Eigen::Vector3d> points;  // clean, on the truth surface, inside on the left
  double area = 0;                      // signed area in the slice (outer > 0, holes < 0)
  Eigen::Vector2d lo, hi;               // extent in slice coordinates
};

struct SliceFrame {
  Eigen::Vector3d n, u, v;  // u x v = n
};

/// All contours of F = 0 in the plane n . x = height.
std::vector<Contour> sliceContours(const PhantomShape& shape, const SliceFrame& fr, double height,
                                   const Eigen::AlignedBox3d& box, const CtOptions& opt,
                                   std::uint64_t sliceKey) {
  const double g = opt.contourGrid;
  // Slice-coordinate rectangle covering the box.
  double s0 = 1e300, s1 = -1e300, t0 = 1e300, t1 = -1e300;
  for (int c = 0; c < 8; ++c) {
    const Eigen::Vector3d p = box.corner(static_cast<Eigen::AlignedBox3d::CornerType>(c));
    s0 = std::min(s0, p.dot(fr.u));
    s1 = std::max(s1, p.dot(fr.u));
    t0 = std::min(t0, p.dot(fr.v));
    t1 = std::max(t1, p.dot(fr.v));
  }
  s0 -= 2 * g;
  t0 -= 2 * g;
  const int ns = static_cast<int>(std::ceil((s1 + 2 * g - s0) / g)) + 1;
  const int nt = static_cast<int>(std::ceil((t1 + 2 * g - t0) / g)) + 1;
  const Eigen::Vector3d origin = height * fr.n;
  auto point = [&](double s, double t) { return Eigen::Vector3d(origin + s * fr.u + t * fr.v); };
  std::vector<double> F(static_cast<std::size_t>(ns) * nt);
  for (int j = 0; j < nt; ++j)
    for (int i = 0; i < ns; ++i) F[i + std::size_t(ns) * j] = shape.value(point(s0 + i * g, t0 + j * g));
  auto val = [&](int i, int j) { return F[i + std::size_t(ns) * j]; };

  // Marching triangles (each square split along its (0,0)-(1,1) diagonal): oriented segments
  // between edge keys, inside (F < 0) on the left.
  auto edgeKey = [&](int i1, int j1, int i2, int j2) -> std::int64_t {
    int type;
    if (j1 == j2) type = 0;
    else if (i1 == i2) type = 1;
    else type = 2;
    const std::int64_t id = std::min(i1, i2) + std::int64_t(ns) * std::min(j1, j2);
    return id * 3 + type;
  };
  std::unordered_map<std::int64_t, std::int64_t> nextOf;  // from-key -> to-key
  std::unordered_map<std::int64_t, Eigen::Vector3d> keyPoint;
  std::unordered_map<std::int64_t, int> inDegree;
  auto edgePoint = [&](std::int64_t key, int i1, int j1, int i2, int j2) {
    if (keyPoint.count(key)) return;
    const double f1 = val(i1, j1), f2 = val(i2, j2);
    const double w = f1 / (f1 - f2);
    const Eigen::Vector3d p = point(s0 + g * (i1 + w * (i2 - i1)), t0 + g * (j1 + w * (j2 - j1)));
    keyPoint.emplace(key, shape.projectInPlane(p, fr.n));
  };
  for (int j = 0; j + 1 < nt; ++j)
    for (int i = 0; i + 1 < ns; ++i) {
      const int tri[2][3][2] = {{{i, j}, {i + 1, j}, {i + 1, j + 1}}, {{i, j}, {i + 1, j + 1}, {i, j + 1}}};
      for (const auto& T : tri) {
        bool in[3];
        int nIn = 0;
        for (int q = 0; q < 3; ++q) nIn += (in[q] = val(T[q][0], T[q][1]) < 0);
        if (nIn == 0 || nIn == 3) continue;
        int odd = 0;
        for (int q = 0; q < 3; ++q)
          if ((nIn == 1) == in[q]) odd = q;
        const int nx = (odd + 1) % 3, pv = (odd + 2) % 3;
        const std::int64_t kNext = edgeKey(T[odd][0], T[odd][1], T[nx][0], T[nx][1]);
        const std::int64_t kPrev = edgeKey(T[odd][0], T[odd][1], T[pv][0], T[pv][1]);
        edgePoint(kNext, T[odd][0], T[odd][1], T[nx][0], T[nx][1]);
        edgePoint(kPrev, T[odd][0], T[odd][1], T[pv][0], T[pv][1]);
        const bool oddInside = in[odd];
        const std::int64_t from = oddInside ? kNext : kPrev, to = oddInside ? kPrev : kNext;
        nextOf[from] = to;
        ++inDegree[to];
        inDegree.emplace(from, 0);
      }
    }

  // Chains: open ones first (start keys without predecessor), then the cycles.
  std::vector<std::pair<std::vector<Eigen::Vector3d>, bool>> chains;
  std::unordered_map<std::int64_t, bool> used;
  auto follow = [&](std::int64_t start, bool closed) {
    std::vector<Eigen::Vector3d> pts;
    std::int64_t k = start;
    while (true) {
      used[k] = true;
      const Eigen::Vector3d& p = keyPoint.at(k);
      if (pts.empty() || (p - pts.back()).norm() > 1e-9) pts.push_back(p);
      const auto it = nextOf.find(k);
      if (it == nextOf.end() || it->second == start) break;
      k = it->second;
      if (used.count(k)) break;
    }
    if (closed && pts.size() > 1 && (pts.front() - pts.back()).norm() <= 1e-9) pts.pop_back();
    chains.emplace_back(std::move(pts), closed);
  };
  std::vector<std::int64_t> keys;
  keys.reserve(inDegree.size());
  for (const auto& kv : inDegree) keys.push_back(kv.first);
  std::sort(keys.begin(), keys.end());  // deterministic order
  for (std::int64_t k : keys)
    if (inDegree[k] == 0 && !used.count(k)) follow(k, false);
  for (std::int64_t k : keys)
    if (!used.count(k)) follow(k, true);

  // Resample each chain by arc length and project again.
  std::vector<Contour> out;
  int chainId = 0;
  for (const auto& [pts, closed] : chains) {
    const int m = static_cast<int>(pts.size());
    const int nSeg = closed ? m : m - 1;
    if (nSeg < 1) continue;
    std::vector<double> cum(nSeg + 1, 0.0);
    for (int q = 0; q < nSeg; ++q) cum[q + 1] = cum[q] + (pts[(q + 1) % m] - pts[q]).norm();
    const double L = cum[nSeg];
    const int nPts = static_cast<int>(std::lround(L / opt.contourSpacing)) + (closed ? 0 : 1);
    if (nPts < 3) continue;
    const double phase = closed ? unitHash(opt.seed, sliceKey, static_cast<std::uint64_t>(chainId)) : 0.0;
    const double step = closed ? L / nPts : L / (nPts - 1);
    Contour c;
    int seg = 0;
    for (int q = 0; q < nPts; ++q) {
      const double s = std::min((phase + q) * step, L);
      while (seg + 1 < nSeg && cum[seg + 1] < s) ++seg;
      const double len = cum[seg + 1] - cum[seg];
      const double w = len > 0 ? (s - cum[seg]) / len : 0.0;
      const Eigen::Vector3d p = (1 - w) * pts[seg] + w * pts[(seg + 1) % m];
      c.points.push_back(shape.projectInPlane(p, fr.n));
    }
    double area = 0;
    c.lo = Eigen::Vector2d::Constant(1e300);
    c.hi = Eigen::Vector2d::Constant(-1e300);
    for (int q = 0; q < nPts; ++q) {
      const Eigen::Vector2d a(c.points[q].dot(fr.u), c.points[q].dot(fr.v));
      const Eigen::Vector2d b(c.points[(q + 1) % nPts].dot(fr.u), c.points[(q + 1) % nPts].dot(fr.v));
      if (closed) area += 0.5 * (a.x() * b.y() - b.x() * a.y());
      c.lo = c.lo.cwiseMin(a);
      c.hi = c.hi.cwiseMax(a);
    }
    c.area = area;
    out.push_back(std::move(c));
    ++chainId;
  }
  return out;
}

void checkFinite(double value, const char* field) {
  if (!std::isfinite(value)) CARPUS_THROW_INPUT("CtOptions.", field, " is ", value, "; expected a finite value");
}

void validate(const CtOptions& o) {
  checkFinite(o.sliceSpacing, "sliceSpacing");
  if (!(o.sliceSpacing > 0)) CARPUS_THROW_INPUT("CtOptions.sliceSpacing is ", o.sliceSpacing, " mm; expected > 0");
  if (!o.sliceNormal.allFinite() || o.sliceNormal.norm() < 1e-12)
    CARPUS_THROW_INPUT("CtOptions.sliceNormal is (", o.sliceNormal.transpose(), "); expected a finite non-zero vector");
  if (o.sliceOffset) checkFinite(*o.sliceOffset, "sliceOffset");
  if (!(o.contourSpacing > 0 && std::isfinite(o.contourSpacing)))
    CARPUS_THROW_INPUT("CtOptions.contourSpacing is ", o.contourSpacing, " mm; expected a finite value > 0");
  if (!(o.contourGrid >= 0.01 && o.contourGrid <= 1.0))
    CARPUS_THROW_INPUT("CtOptions.contourGrid is ", o.contourGrid, " mm; expected a value in [0.01, 1]");
  if (!(o.noiseSigma >= 0 && std::isfinite(o.noiseSigma)))
    CARPUS_THROW_INPUT("CtOptions.noiseSigma is ", o.noiseSigma, " mm; expected a finite value >= 0");
  if (!(o.spuriousFraction >= 0 && o.spuriousFraction < 1))
    CARPUS_THROW_INPUT("CtOptions.spuriousFraction is ", o.spuriousFraction, "; expected a value in [0, 1)");
  if (!(o.spuriousMinDepth >= 0 && std::isfinite(o.spuriousMinDepth)))
    CARPUS_THROW_INPUT("CtOptions.spuriousMinDepth is ", o.spuriousMinDepth, " mm; expected a finite value >= 0");
  for (std::size_t i = 0; i < o.missingHalfSpaces.size(); ++i) {
    const auto& h = o.missingHalfSpaces[i];
    if (!h.normal.allFinite() || h.normal.norm() < 1e-12 || !std::isfinite(h.offset))
      CARPUS_THROW_INPUT("CtOptions.missingHalfSpaces[", i, "] has normal (", h.normal.transpose(),
                         ") and offset ", h.offset, "; expected a finite non-zero normal and a finite offset");
  }
  for (std::size_t i = 0; i < o.missingSpheres.size(); ++i) {
    const auto& s = o.missingSpheres[i];
    if (!s.center.allFinite() || !(s.radius >= 0 && std::isfinite(s.radius)))
      CARPUS_THROW_INPUT("CtOptions.missingSpheres[", i, "] has centre (", s.center.transpose(),
                         ") and radius ", s.radius, "; expected a finite centre and a finite radius >= 0");
  }
  const Eigen::Matrix3d& R = o.rotation;
  if (!R.allFinite() || (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-9 ||
      std::abs(R.determinant() - 1.0) > 1e-9)
    CARPUS_THROW_INPUT("CtOptions.rotation is not a rotation (orthonormal, det +1 to 1e-9): det ", R.determinant(),
                       ", |R^T R - I|max ", (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff());
  if (!o.translation.allFinite())
    CARPUS_THROW_INPUT("CtOptions.translation is (", o.translation.transpose(), "); expected finite values");
}

bool inMissingRegion(const CtOptions& o, const Eigen::Vector3d& x) {
  for (const auto& h : o.missingHalfSpaces)
    if (h.normal.dot(x) > h.offset) return true;
  for (const auto& s : o.missingSpheres)
    if ((x - s.center).norm() < s.radius) return true;
  return false;
}

}  // namespace

MissingHalfSpace missingCap(const PhantomShape& shape, const Eigen::Vector3d& axis, double depth) {
  if (!axis.allFinite() || axis.norm() < 1e-12)
    CARPUS_THROW_INPUT("missingCap(", shape.name(), "): axis (", axis.transpose(), ") must be finite and non-zero");
  if (!(depth >= 0 && std::isfinite(depth)))
    CARPUS_THROW_INPUT("missingCap(", shape.name(), "): depth is ", depth, " mm; expected a finite value >= 0");
  const Eigen::Vector3d a = axis.normalized();
  return {a, shape.support(a) - depth};
}

CtSampling sampleCt(const PhantomShape& shape, const CtOptions& optIn) {
  validate(optIn);
  CtOptions opt = optIn;
  SliceFrame fr;
  fr.n = opt.sliceNormal.normalized();
  const Eigen::Vector3d ref = std::abs(fr.n.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  fr.u = (ref - ref.dot(fr.n) * fr.n).normalized();
  fr.v = fr.n.cross(fr.u);
  opt.sliceNormal = fr.n;
  if (!opt.sliceOffset) opt.sliceOffset = Random(splitmix(opt.seed) ^ 1).uniform() * opt.sliceSpacing;
  const double offset = *opt.sliceOffset, sp = opt.sliceSpacing;

  // Slice planes through the box of the shape.
  const Eigen::AlignedBox3d& box = shape.boundingBox();
  double hmin = 1e300, hmax = -1e300;
  for (int c = 0; c < 8; ++c) {
    const double h = fr.n.dot(box.corner(static_cast<Eigen::AlignedBox3d::CornerType>(c)));
    hmin = std::min(hmin, h);
    hmax = std::max(hmax, h);
  }
  const long k0 = static_cast<long>(std::ceil((hmin - offset) / sp));
  const long k1 = static_cast<long>(std::floor((hmax - offset) / sp));
  const int nPlanes = static_cast<int>(std::max(0L, k1 - k0 + 1));
  // For the open shape, contours are found in a box extended below the cut, so that they close.
  Eigen::AlignedBox3d extractBox = box;
  if (shape.isOpen()) extractBox.min().z() -= box.sizes().z();
  std::vector<std::vector<Contour>> perPlane(nPlanes);
  tbb::parallel_for(0, nPlanes, [&](int q) {
    const long k = k0 + q;
    perPlane[q] = sliceContours(shape, fr, offset + static_cast<double>(k) * sp, extractBox, opt, static_cast<std::uint64_t>(k));
  });
  int first = 0, last = nPlanes - 1;
  while (first <= last && perPlane[first].empty()) ++first;
  while (last >= first && perPlane[last].empty()) --last;

  CtSampling out;
  const Eigen::Matrix3d& R = opt.rotation;
  const Eigen::Vector3d& t = opt.translation;
  std::vector<Eigen::Vector3d> clean, noisy;
  std::vector<int> sliceOf, contourOf;
  std::vector<double> sliceArea;
  std::vector<std::pair<Eigen::Vector2d, Eigen::Vector2d>> sliceExtent;
  Random noise(splitmix(opt.seed) ^ 2);
  int contourId = 0;
  for (int q = first; q <= last; ++q) {
    const int slice = q - first;
    const double h = offset + static_cast<double>(k0 + q) * sp;
    out.slicePositions.push_back(h);
    out.contoursPerSlice.push_back(static_cast<int>(perPlane[q].size()));
    double area = 0;
    Eigen::Vector2d lo = Eigen::Vector2d::Constant(1e300), hi = Eigen::Vector2d::Constant(-1e300);
    for (const Contour& c : perPlane[q]) {
      area += c.area;
      lo = lo.cwiseMin(c.lo);
      hi = hi.cwiseMax(c.hi);
      for (const Eigen::Vector3d& p : c.points) {
        if (shape.isOpen() && !(p.z() > shape.cutHeight())) continue;
        if (inMissingRegion(opt, p)) continue;
        clean.push_back(p);
        Eigen::Vector3d y = p;
        if (opt.noiseSigma > 0) {
          const Eigen::Vector2d z = noise.normalPair();
          y += opt.noiseSigma * (z.x() * fr.u + z.y() * fr.v);
        }
        noisy.push_back(y);
        sliceOf.push_back(slice);
        contourOf.push_back(contourId);
      }
      ++contourId;
    }
    sliceArea.push_back(std::max(0.0, area));
    sliceExtent.emplace_back(lo, hi);
  }
  out.nContours = contourId;
  out.nSurfacePoints = static_cast<int>(clean.size());

  // Noise floor: mean distance of the noisy points to the truth.
  std::vector<double> dist(noisy.size());
  tbb::parallel_for(std::size_t(0), noisy.size(),
                    [&](std::size_t i) { dist[i] = std::abs(shape.signedDistanceToTruth(noisy[i])); });
  double sum = 0;
  for (double d : dist) sum += d;
  out.noiseFloor = noisy.empty() ? 0.0 : sum / static_cast<double>(noisy.size());

  // Spurious points inside the bone.
  const long nSpurious = std::lround(opt.spuriousFraction * out.nSurfacePoints);
  if (nSpurious > 0) {
    Random rng(splitmix(opt.seed) ^ 3);
    std::vector<double> cum(sliceArea.size() + 1, 0.0);
    for (std::size_t i = 0; i < sliceArea.size(); ++i) cum[i + 1] = cum[i] + sliceArea[i];
    if (opt.spuriousOnSlices && !(cum.back() > 0))
      CARPUS_THROW_INPUT("sampleCt(", shape.name(), "): no slice cross-section to place spurious points in");
    const long maxAttempts = 1000 * nSpurious + 100000;
    long attempts = 0, placed = 0;
    while (placed < nSpurious) {
      if (++attempts > maxAttempts)
        CARPUS_THROW_INPUT("sampleCt(", shape.name(), "): could not place ", nSpurious,
                           " spurious points at least ", opt.spuriousMinDepth,
                           " mm deep outside the missing regions (placed ", placed, ")");
      Eigen::Vector3d x;
      int slice = -1;
      if (opt.spuriousOnSlices) {
        const double r = rng.uniform() * cum.back();
        slice = static_cast<int>(std::upper_bound(cum.begin(), cum.end(), r) - cum.begin()) - 1;
        slice = std::clamp(slice, 0, static_cast<int>(sliceArea.size()) - 1);
        if (!(sliceArea[slice] > 0)) continue;
        const auto& [lo, hi] = sliceExtent[slice];
        const double s = lo.x() + rng.uniform() * (hi.x() - lo.x());
        const double tt = lo.y() + rng.uniform() * (hi.y() - lo.y());
        x = out.slicePositions[slice] * fr.n + s * fr.u + tt * fr.v;
      } else {
        for (int i = 0; i < 3; ++i) x(i) = box.min()(i) + rng.uniform() * (box.max()(i) - box.min()(i));
      }
      if (!shape.isInside(x) || inMissingRegion(opt, x)) continue;
      if (opt.spuriousMinDepth > 0 && shape.signedDistanceToTruth(x) > -opt.spuriousMinDepth) continue;
      clean.push_back(x);
      noisy.push_back(x);
      sliceOf.push_back(slice);
      contourOf.push_back(-1);
      ++placed;
    }
  }
  out.nSpuriousPoints = static_cast<int>(nSpurious);

  // Rigid motion into the output frame.
  const Eigen::Index nAll = static_cast<Eigen::Index>(clean.size());
  out.points.resize(nAll, 3);
  out.cleanPoints.resize(nAll, 3);
  out.sliceIndex.resize(nAll);
  out.contourIndex.resize(nAll);
  for (Eigen::Index i = 0; i < nAll; ++i) {
    out.points.row(i) = (R * noisy[i] + t).transpose();
    out.cleanPoints.row(i) = (R * clean[i] + t).transpose();
    out.sliceIndex(i) = sliceOf[i];
    out.contourIndex(i) = contourOf[i];
  }
  out.sliceNormal = R * fr.n;
  for (double& h : out.slicePositions) h += out.sliceNormal.dot(t);
  for (const auto& l : shape.landmarks()) out.landmarks.push_back({l.name, R * l.position + t});
  out.options = opt;
  return out;
}

// --- writer ------------------------------------------------------------------------------------

namespace {

std::string jsonNumber(double v) {
  if (!std::isfinite(v)) return "null";
  std::ostringstream os;
  os << std::setprecision(17) << v;
  return os.str();
}

std::string jsonString(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    out += c;
  }
  return out + "\"";
}

std::string jsonVector(const Eigen::Vector3d& v) {
  return "[" + jsonNumber(v.x()) + ", " + jsonNumber(v.y()) + ", " + jsonNumber(v.z()) + "]";
}

PolygonMesh moved(PolygonMesh m, const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  for (Eigen::Index i = 0; i < m.vertices.rows(); ++i)
    m.vertices.row(i) = (R * m.vertices.row(i).transpose() + t).transpose();
  for (Eigen::Index i = 0; i < m.normals.rows(); ++i)
    m.normals.row(i) = (R * m.normals.row(i).transpose()).transpose();
  return m;
}

}  // namespace

void writePhantom(const std::string& dir, const PhantomShape& shape, const CtSampling& sampling,
                  const PhantomWriteOptions& options) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec || !fs::is_directory(dir))
    CARPUS_THROW_INPUT(dir, ": cannot create the phantom folder (", ec.message(), ")");
  const fs::path base(dir);
  const CtOptions& o = sampling.options;
  const Eigen::Matrix3d& R = o.rotation;
  const Eigen::Vector3d& t = o.translation;

  writePointCloud((base / "points.xyz").string(), sampling.points);
  if (options.writeClean) writePointCloud((base / "clean.xyz").string(), sampling.cleanPoints);
  const PolygonMesh truth = moved(truthMesh(shape, options.truthSpacing), R, t);
  writeMesh((base / "truth.ply").string(), truth);
  const PolygonMesh generator = moved(phantomGenerator(shape), R, t);
  writeMesh((base / "generator.obj").string(), generator);
  writeFileAtomically((base / "landmarks.csv").string(), [&](std::ostream& os) {
    os << "name,x,y,z\n" << std::setprecision(17);
    for (const auto& l : sampling.landmarks)
      os << l.name << ',' << l.position.x() << ',' << l.position.y() << ',' << l.position.z() << '\n';
  });

  writeFileAtomically((base / "summary.json").string(), [&](std::ostream& os) {
    const ShapeVariation& v = shape.variation();
    os << "{\n  \"format\": \"carpus-phantom 1\",\n";
    os << "  \"shape\": " << jsonString(shape.name()) << ",\n";
    os << "  \"variation\": {\"scale\": " << jsonNumber(v.scale) << ", \"proportions\": "
       << jsonVector(v.proportions) << ", \"seed\": " << v.seed << ", \"amount\": " << jsonNumber(v.amount)
       << "},\n";
    os << "  \"axis_scales\": " << jsonVector(shape.axisScales()) << ",\n";
    os << "  \"parameters\": {";
    for (std::size_t i = 0; i < shape.parameters().size(); ++i)
      os << (i ? ", " : "") << jsonString(shape.parameters()[i].first) << ": "
         << jsonNumber(shape.parameters()[i].second);
    os << "},\n";
    os << "  \"open\": " << (shape.isOpen() ? "true" : "false") << ", \"cut_z\": "
       << jsonNumber(shape.cutHeight()) << ", \"genus\": " << shape.genus()
       << ", \"boundary_loops\": " << shape.nBoundaryLoops() << ",\n";
    os << "  \"ct\": {\"slice_spacing\": " << jsonNumber(o.sliceSpacing) << ", \"slice_normal\": "
       << jsonVector(o.sliceNormal) << ", \"slice_offset\": " << jsonNumber(o.sliceOffset.value_or(0))
       << ", \"contour_spacing\": " << jsonNumber(o.contourSpacing) << ", \"contour_grid\": "
       << jsonNumber(o.contourGrid) << ", \"noise_sigma\": " << jsonNumber(o.noiseSigma)
       << ", \"seed\": " << o.seed << ", \"spurious_fraction\": " << jsonNumber(o.spuriousFraction)
       << ", \"spurious_min_depth\": " << jsonNumber(o.spuriousMinDepth) << ", \"spurious_on_slices\": "
       << (o.spuriousOnSlices ? "true" : "false") << ",\n         \"missing_half_spaces\": [";
    for (std::size_t i = 0; i < o.missingHalfSpaces.size(); ++i)
      os << (i ? ", " : "") << "{\"normal\": " << jsonVector(o.missingHalfSpaces[i].normal)
         << ", \"offset\": " << jsonNumber(o.missingHalfSpaces[i].offset) << "}";
    os << "], \"missing_spheres\": [";
    for (std::size_t i = 0; i < o.missingSpheres.size(); ++i)
      os << (i ? ", " : "") << "{\"center\": " << jsonVector(o.missingSpheres[i].center)
         << ", \"radius\": " << jsonNumber(o.missingSpheres[i].radius) << "}";
    os << "]},\n";
    os << "  \"transform\": [";
    for (int r = 0; r < 4; ++r) {
      os << (r ? ", " : "") << "[";
      for (int c = 0; c < 4; ++c) {
        const double x = r < 3 ? (c < 3 ? R(r, c) : t(r)) : (c < 3 ? 0.0 : 1.0);
        os << (c ? ", " : "") << jsonNumber(x);
      }
      os << "]";
    }
    os << "],\n";
    os << "  \"surface_points\": " << sampling.nSurfacePoints << ", \"spurious_points\": "
       << sampling.nSpuriousPoints << ", \"contours\": " << sampling.nContours << ", \"slices\": "
       << sampling.slicePositions.size() << ",\n";
    os << "  \"noise_floor\": " << jsonNumber(sampling.noiseFloor) << ",\n";
    os << "  \"slice_normal_output\": " << jsonVector(sampling.sliceNormal) << ",\n  \"slice_positions\": [";
    for (std::size_t i = 0; i < sampling.slicePositions.size(); ++i)
      os << (i ? ", " : "") << jsonNumber(sampling.slicePositions[i]);
    os << "],\n  \"landmarks\": {";
    for (std::size_t i = 0; i < sampling.landmarks.size(); ++i)
      os << (i ? ", " : "") << jsonString(sampling.landmarks[i].name) << ": "
         << jsonVector(sampling.landmarks[i].position);
    os << "},\n";
    os << "  \"truth_mesh\": {\"file\": \"truth.ply\", \"spacing\": " << jsonNumber(options.truthSpacing)
       << ", \"vertices\": " << truth.nVertices() << ", \"triangles\": " << truth.nFaces() << "},\n";
    os << "  \"generator\": {\"file\": \"generator.obj\", \"vertices\": " << generator.nVertices()
       << ", \"faces\": " << generator.nFaces() << "},\n";
    os << "  \"files\": [\"points.xyz\", " << (options.writeClean ? "\"clean.xyz\", " : "")
       << "\"truth.ply\", \"generator.obj\", \"landmarks.csv\", \"summary.json\"]\n}\n";
  });
}

}  // namespace carpus::fit
