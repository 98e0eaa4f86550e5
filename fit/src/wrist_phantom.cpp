// The phantom wrist: bone table, motion law, world-frame CT sampling and joint-space measurement.
// See docs/phantom.md, "Phantom wrist".
#include "carpus/fit/wrist_phantom.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>

namespace carpus::fit {

namespace {

constexpr double kPi = 3.14159265358979323846;
double deg(double d) { return d * kPi / 180.0; }

enum class Group { Fixed, Hand, Scaphoid, Lunate };

struct BoneSpec {
  const char* name;
  const char* shape;
  Group group;
  double scale;
  Eigen::Vector3d proportions;
  Eigen::Vector3d rotation1;    // placement rotation R2 * R1 (shape -> world), each a rotation
  Eigen::Vector3d rotation2;    // vector in degrees
  Eigen::Vector3d translation;  // mm, world
};

// Placements. The rotations were chosen by hand (anatomical orientation of each bone); the
// translations started from a hand layout and were then tuned offline by the disabled test
// WristPhantom.DISABLED_TunePlacements (tests/fit/wrist_phantom_test.cpp): a few Gauss-Newton steps on
// the bone translations (radius and capitate fixed) towards a 1.5 mm joint space at neutral for every
// articulation, >= 0.7 mm for every articulation in every position and >= 1 mm for every other
// pair; its printout (two runs of 10 steps) is pasted here. Then, by hand, the capitate was scaled
// to 0.97 and the hamate moved 0.2 mm ulnarly, to lift the capitate joint spaces above 0.8 mm at
// neutral and lunate-hamate above 0.3 mm in ext40. Measured gaps: docs/phantom.md.
// clang-format off
const std::vector<BoneSpec>& boneSpecs() {
  static const std::vector<BoneSpec> specs = {
    {"radius",     "radius",     Group::Fixed,    1.00, {1.00, 1.00, 1.00}, {0, 0, 0}, {0, 0, 0},          {2.50, 0.00, -21.00}},
    {"ulna",       "ulna",       Group::Fixed,    1.00, {1.00, 1.00, 1.00}, {0, 0, 0}, {0, 0, 0},          {-18.39, -2.97, -23.28}},
    {"scaphoid",   "scaphoid",   Group::Scaphoid, 1.00, {1.00, 1.00, 1.00}, {127.28, 0, 127.28}, {30, -15, 0}, {12.15, -1.23, -3.33}},
    {"lunate",     "lunate",     Group::Lunate,   1.00, {0.90, 1.00, 1.00}, {0, 15, 0}, {0, 0, 0},         {-5.59, -2.25, -9.07}},
    {"triquetrum", "triquetrum", Group::Lunate,   1.00, {1.00, 1.00, 1.00}, {0, -20, 0}, {0, 0, 0},        {-20.67, -2.96, -4.21}},
    {"pisiform",   "pisiform",   Group::Lunate,   1.00, {1.00, 1.00, 1.00}, {0, 0, 0}, {0, 0, 0},          {-18.87, -13.32, -8.35}},
    {"trapezium",  "trapezium",  Group::Hand,     1.00, {1.00, 1.00, 1.00}, {0, 0, 30}, {0, 0, 0},         {21.31, -11.51, 11.84}},
    {"trapezoid",  "trapezoid",  Group::Hand,     1.00, {1.00, 1.00, 1.00}, {0, 0, 0}, {0, 0, 0},          {12.37, -1.78, 14.04}},
    {"capitate",   "capitate",   Group::Hand,     0.97, {1.00, 1.00, 1.00}, {0, 0, 0}, {0, 0, 0},          {0.00, 0.00, 5.00}},
    {"hamate",     "hamate",     Group::Hand,     1.00, {1.00, 1.00, 1.00}, {0, 0, 0}, {0, 0, 0},          {-12.91, 6.60, 7.10}},
    {"mc1",        "metacarpal", Group::Hand,     1.00, {0.80, 0.85, 1.00}, {0, 0, 0}, {20, 25, 0},        {25.09, -8.83, 24.44}},
    {"mc2",        "metacarpal", Group::Hand,     1.00, {0.75, 0.90, 1.00}, {0, 0, 0}, {0, 0, 0},          {12.64, 0.26, 26.41}},
    {"mc3",        "metacarpal", Group::Hand,     1.00, {0.75, 0.95, 1.00}, {0, 0, 0}, {0, 0, 0},          {0.40, 1.33, 26.37}},
    {"mc4",        "metacarpal", Group::Hand,     0.95, {0.70, 0.85, 1.00}, {0, 0, 0}, {0, 0, 0},          {-10.05, 1.25, 20.95}},
    {"mc5",        "metacarpal", Group::Hand,     0.95, {0.70, 0.85, 1.00}, {0, 0, 0}, {0, -10, 0},        {-20.36, 0.42, 16.94}},
  };
  return specs;
}
// clang-format on

/// Metacarpal shape frames are the anatomical frame turned 180 degrees about y (z from the shaft to
/// the base); their placements undo that first, then apply the spec's rotation.
Eigen::Matrix3d rotationVector(const Eigen::Vector3d& w);

Eigen::Matrix3d rotationOf(const BoneSpec& s) {
  Eigen::Matrix3d R = rotationVector(s.rotation2 * (kPi / 180.0)) * rotationVector(s.rotation1 * (kPi / 180.0));
  if (std::string(s.shape) == "metacarpal") R = R * Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitY()).toRotationMatrix();
  return R;
}

struct PositionSpec {
  const char* name;
  double flexion, deviation;
};
const std::vector<PositionSpec> kPositions = {
    {"neutral", 0, 0}, {"flex20", 20, 0}, {"flex40", 40, 0}, {"ext20", -20, 0}, {"ext40", -40, 0},
    {"rd10", 0, 10},   {"rd20", 0, 20},   {"ud10", 0, -10},  {"ud25", 0, -25},  {"dart", -30, 15}};

// Articulating pairs by name.
const std::vector<std::pair<const char*, const char*>> kArticulations = {
    {"radius", "ulna"},          {"radius", "scaphoid"},    {"radius", "lunate"},
    {"scaphoid", "lunate"},      {"lunate", "triquetrum"},  {"triquetrum", "pisiform"},
    {"scaphoid", "capitate"},    {"lunate", "capitate"},    {"scaphoid", "trapezium"},
    {"scaphoid", "trapezoid"},   {"trapezium", "trapezoid"}, {"trapezoid", "capitate"},
    {"capitate", "hamate"},      {"lunate", "hamate"},      {"triquetrum", "hamate"},
    {"mc1", "trapezium"},        {"mc2", "trapezoid"},      {"mc3", "capitate"},
    {"mc4", "hamate"},           {"mc5", "hamate"},         {"mc2", "mc3"},
    {"mc3", "mc4"},              {"mc4", "mc5"}};

std::string joined(const std::vector<std::string>& names) {
  std::string s;
  for (std::size_t i = 0; i < names.size(); ++i) s += (i ? ", " : "") + names[i];
  return s;
}

std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

Eigen::Matrix3d rotationVector(const Eigen::Vector3d& w) {
  const double a = w.norm();
  if (a == 0) return Eigen::Matrix3d::Identity();
  return Eigen::AngleAxisd(a, w / a).toRotationMatrix();
}

}  // namespace

const std::vector<std::string>& wristBoneNames() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n;
    for (const auto& s : boneSpecs()) n.emplace_back(s.name);
    return n;
  }();
  return names;
}

int WristPhantom::boneIndex(const std::string& name) const {
  for (int b = 0; b < nBones(); ++b)
    if (bones[b].name == name) return b;
  std::vector<std::string> names;
  for (const auto& b : bones) names.push_back(b.name);
  CARPUS_THROW_INPUT("unknown wrist bone '", name, "'; bones: ", joined(names));
}

int WristPhantom::positionIndex(const std::string& name) const {
  for (int p = 0; p < nPositions(); ++p)
    if (positions[p].name == name) return p;
  std::vector<std::string> names;
  for (const auto& p : positions) names.push_back(p.name);
  CARPUS_THROW_INPUT("unknown wrist position '", name, "'; positions: ", joined(names));
}

Eigen::Isometry3d WristPhantom::pose(int bone, int position) const {
  if (bone < 0 || bone >= nBones()) CARPUS_THROW_INPUT("wrist bone index ", bone, " is out of range [0, ", nBones(), ")");
  if (position < 0 || position >= nPositions())
    CARPUS_THROW_INPUT("wrist position index ", position, " is out of range [0, ", nPositions(), ")");
  return positions[position].motion[bone] * bones[bone].placement;
}

WristPosition makeWristPosition(const WristPhantom& phantom, const std::string& name, double flexionDeg,
                                double radialDeviationDeg) {
  if (!(std::abs(flexionDeg) <= 60) || !(std::abs(radialDeviationDeg) <= 60))
    CARPUS_THROW_INPUT("wrist position '", name, "': angles (", flexionDeg, ", ", radialDeviationDeg,
                       ") degrees; expected both in [-60, 60]");
  WristPosition p;
  p.name = name;
  p.flexionDeg = flexionDeg;
  p.radialDeviationDeg = radialDeviationDeg;
  const double f = deg(flexionDeg), r = deg(radialDeviationDeg);
  for (const WristBone& b : phantom.bones) {
    Group g = Group::Fixed;
    for (const auto& s : boneSpecs())
      if (b.name == s.name) g = s.group;
    Eigen::Vector3d w = Eigen::Vector3d::Zero();
    switch (g) {
      case Group::Fixed: break;
      case Group::Hand: w = Eigen::Vector3d(f, r, 0); break;
      case Group::Scaphoid: w = Eigen::Vector3d(0.7 * f + 0.25 * r, 0.6 * r, 0); break;
      case Group::Lunate: w = Eigen::Vector3d(0.5 * f + 0.2 * r, 0.5 * r, 0); break;
    }
    Eigen::Isometry3d m = Eigen::Isometry3d::Identity();
    m.linear() = rotationVector(w);  // about the world origin, the capitate head centre
    p.motion.push_back(m);
  }
  return p;
}

WristPhantom makeWristPhantom(const WristPhantomOptions& options) {
  const int nMax = static_cast<int>(kPositions.size());
  if (options.positions < 1 || options.positions > nMax)
    CARPUS_THROW_INPUT("WristPhantomOptions.positions is ", options.positions, "; expected 1..", nMax);
  if (!(options.variationAmount >= 0 && options.variationAmount <= 0.1))
    CARPUS_THROW_INPUT("WristPhantomOptions.variationAmount is ", options.variationAmount,
                       "; expected a value in [0, 0.1]");
  WristPhantom w;
  const auto& specs = boneSpecs();
  std::vector<const ShapeVariation*> extra(specs.size(), nullptr);
  for (const auto& [name, variation] : options.boneVariations) {
    std::size_t b = 0;
    while (b < specs.size() && name != specs[b].name) ++b;
    if (b == specs.size())
      CARPUS_THROW_INPUT("WristPhantomOptions.boneVariations: unknown wrist bone '", name, "'; bones: ",
                         joined(wristBoneNames()));
    if (extra[b]) CARPUS_THROW_INPUT("WristPhantomOptions.boneVariations: bone '", name, "' appears twice");
    extra[b] = &variation;
  }
  for (std::size_t b = 0; b < specs.size(); ++b) {
    const BoneSpec& s = specs[b];
    ShapeVariation v;
    v.scale = s.scale;
    v.proportions = s.proportions;
    if (options.seed != 0) {
      v.seed = splitmix64(options.seed + b);
      if (v.seed == 0) v.seed = 1;
      v.amount = options.variationAmount;
    }
    if (extra[b]) {
      v.scale *= extra[b]->scale;
      v.proportions = v.proportions.cwiseProduct(extra[b]->proportions);
      if (extra[b]->seed != 0) {
        v.seed = extra[b]->seed;
        v.amount = extra[b]->amount;
      }
    }
    WristBone bone{s.name, makeShape(s.shape, v), Eigen::Isometry3d::Identity()};
    bone.placement.linear() = rotationOf(s);
    bone.placement.translation() = s.translation;
    w.bones.push_back(std::move(bone));
  }
  for (int p = 0; p < options.positions; ++p)
    w.positions.push_back(makeWristPosition(w, kPositions[p].name, kPositions[p].flexion, kPositions[p].deviation));
  for (const auto& [a, b] : kArticulations) {
    const int i = w.boneIndex(a), j = w.boneIndex(b);
    w.articulations.emplace_back(std::min(i, j), std::max(i, j));
  }
  return w;
}

CtSampling sampleWristBone(const WristPhantom& phantom, int bone, int position, CtOptions options) {
  const Eigen::Isometry3d T = phantom.pose(bone, position);
  if (!options.rotation.isIdentity(0) || !options.translation.isZero(0))
    CARPUS_THROW_INPUT("sampleWristBone: CtOptions.rotation and translation must be the identity "
                       "(the output frame is the world)");
  if (!(options.sliceNormal.norm() > 0))
    CARPUS_THROW_INPUT("CtOptions.sliceNormal is (", options.sliceNormal.transpose(), "); expected a nonzero vector");
  if (!(options.sliceSpacing > 0)) CARPUS_THROW_INPUT("CtOptions.sliceSpacing is ", options.sliceSpacing, " mm; expected > 0");
  const Eigen::Vector3d nWorld = options.sliceNormal.normalized();
  double offsetWorld;
  if (options.sliceOffset) {
    offsetWorld = *options.sliceOffset;
  } else {  // one offset per scan (seed), the same for every bone and position
    const std::uint64_t h = splitmix64(options.seed ^ 0x5ca11ed5ca11ed5ULL);
    offsetWorld = static_cast<double>(h >> 11) * 0x1.0p-53 * options.sliceSpacing;
  }
  // World planes nWorld . y = offset + k s; with y = R x + t: (R^T nWorld) . x = offset - nWorld . t + k s.
  options.sliceNormal = T.linear().transpose() * nWorld;
  double shapeOffset = offsetWorld - nWorld.dot(T.translation());
  shapeOffset -= std::floor(shapeOffset / options.sliceSpacing) * options.sliceSpacing;
  options.sliceOffset = shapeOffset;
  options.rotation = T.linear();
  options.translation = T.translation();
  return sampleCt(phantom.bones[bone].shape, options);
}

PolygonMesh wristTruthMesh(const WristPhantom& phantom, int bone, int position, double spacing) {
  const Eigen::Isometry3d T = phantom.pose(bone, position);
  PolygonMesh m = truthMesh(phantom.bones[bone].shape, spacing);
  m.vertices = ((m.vertices * T.linear().transpose()).rowwise() + T.translation().transpose()).eval();
  if (m.normals.rows() == m.vertices.rows()) m.normals = (m.normals * T.linear().transpose()).eval();
  return m;
}

Eigen::MatrixXd measureWristGaps(const WristPhantom& phantom, const std::vector<std::pair<int, int>>& pairs,
                                 double spacing) {
  const int nb = phantom.nBones(), np = phantom.nPositions();
  for (const auto& [a, b] : pairs)
    if (a < 0 || a >= nb || b < 0 || b >= nb || a == b)
      CARPUS_THROW_INPUT("measureWristGaps: pair (", a, ", ", b, ") is not two distinct bones of [0, ", nb, ")");
  // Shape-frame truth-mesh vertices of the bones that occur.
  std::vector<Eigen::MatrixX3d> verts(nb);
  std::vector<char> used(nb, 0);
  for (const auto& [a, b] : pairs) used[a] = used[b] = 1;
  std::vector<int> usedList;
  for (int b = 0; b < nb; ++b)
    if (used[b]) usedList.push_back(b);
  for (int b : usedList) verts[b] = truthMesh(phantom.bones[b].shape, spacing).vertices;

  Eigen::MatrixXd gaps(static_cast<Eigen::Index>(pairs.size()), np);
  const int nTasks = static_cast<int>(pairs.size()) * np;
  tbb::parallel_for(0, nTasks, [&](int task) {
    const int i = task / np, p = task % np;
    const auto [a, b] = pairs[i];
    const PhantomShape& A = phantom.bones[a].shape;
    const PhantomShape& B = phantom.bones[b].shape;
    const Eigen::Isometry3d TA = phantom.pose(a, p), TB = phantom.pose(b, p);
    double best = std::numeric_limits<double>::infinity();
    Eigen::Vector3d bestX = Eigen::Vector3d::Zero();  // a point of A (world) at the best gap
    // From the vertices of `from` (shape frame of from) to the surface of `to`.
    auto oneWay = [&](int from, const Eigen::Isometry3d& Tf, const PhantomShape& to, const Eigen::Isometry3d& Tt,
                      bool fromIsA) {
      const Eigen::Isometry3d M = Tt.inverse() * Tf;  // from's shape frame -> to's shape frame
      Eigen::AlignedBox3d box = to.boundingBox();
      box.min().array() -= 6.0;
      box.max().array() += 6.0;
      std::vector<std::pair<double, int>> cand;
      const Eigen::MatrixX3d& V = verts[from];
      for (Eigen::Index v = 0; v < V.rows(); ++v) {
        const Eigen::Vector3d x = M * Eigen::Vector3d(V.row(v).transpose());
        if (!box.contains(x)) continue;
        cand.emplace_back(to.value(x), static_cast<int>(v));
      }
      const std::size_t keep = std::min<std::size_t>(cand.size(), 24);
      std::partial_sort(cand.begin(), cand.begin() + static_cast<std::ptrdiff_t>(keep), cand.end());
      for (std::size_t c = 0; c < keep; ++c) {
        const Eigen::Vector3d xs = Eigen::Vector3d(V.row(cand[c].second).transpose());
        const double d = to.signedDistanceToTruth(M * xs);
        if (d < best) {
          best = d;
          bestX = fromIsA ? Eigen::Vector3d(Tf * xs) : Eigen::Vector3d(Tt * to.closestPointOnTruth(M * xs));
        }
      }
    };
    oneWay(a, TA, B, TB, true);
    oneWay(b, TB, A, TA, false);
    // Separated: refine the closest pair by alternating projections x (on A) -> y (on B) -> x.
    if (std::isfinite(best) && best > 0) {
      Eigen::Vector3d x = bestX;
      for (int it = 0; it < 60; ++it) {
        const Eigen::Vector3d y = TB * B.closestPointOnTruth(TB.inverse() * x);
        const Eigen::Vector3d xn = TA * A.closestPointOnTruth(TA.inverse() * y);
        const double d = (xn - y).norm();
        const bool done = (xn - x).norm() < 1e-10;
        x = xn;
        if (B.signedDistanceToTruth(TB.inverse() * x) > 0) best = std::min(best, d);
        if (done) break;
      }
    }
    gaps(i, p) = best;
  });
  return gaps;
}

}  // namespace carpus::fit
