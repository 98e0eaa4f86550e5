// Phantom shapes: implicit functions, exact closest point, landmarks, generator polyhedra.
// See docs/phantom.md for the formulas.
#include "carpus/fit/phantom.h"

#include <tbb/task_arena.h>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>
#include <mutex>
#include <random>
#include <unordered_map>

namespace carpus::fit {

namespace {

constexpr double kPi = 3.14159265358979323846;
double deg(double d) { return d * kPi / 180.0; }

// ---------------------------------------------------------------------------------------------
// Primitives. Each is C^inf on all of R^3 and a first-order signed distance near its surface.

/// Ellipsoid-like primitive  f = (|p/a|^2 - 1) / (2 sqrt(|p/a^2|^2 + eta^2)),  p = A^T (x - c).
/// On the surface |grad f| = k1 / sqrt(k1^2 + eta^2) with k1 = |p/a^2| >= 1/a_max, and
/// eta = 0.25/a_max, so |grad f| >= 0.97 there; f is bounded inside (f(c) = -2 a_max).
/// Torus-like primitive (elliptic tube around the local z axis):
///   rho = sqrt(px^2 + py^2 + delta^2), q = (rho - R, pz), the same formula in 2D with radii (b_r, b_z).
struct Primitive {
  enum class Kind { Ellipsoid, Torus } kind = Kind::Ellipsoid;
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  Eigen::Matrix3d axes = Eigen::Matrix3d::Identity();  // columns: local x, y, z
  Eigen::Vector3d radii = Eigen::Vector3d::Ones();     // ellipsoid semi-axes; torus (b_r, -, b_z)
  double ringRadius = 0;                               // torus R
  double eta = 0;

  double eval(const Eigen::Vector3d& x, Eigen::Vector3d& grad) const {
    const Eigen::Vector3d p = axes.transpose() * (x - center);
    if (kind == Kind::Ellipsoid) {
      const Eigen::Vector3d a2 = radii.cwiseProduct(radii);
      const Eigen::Vector3d w = p.cwiseQuotient(a2);           // p / a^2
      const double k0sq = p.dot(w);                            // |p/a|^2
      const double k1sq = w.squaredNorm();
      const double k1r = std::sqrt(k1sq + eta * eta);
      const double f = (k0sq - 1.0) / (2.0 * k1r);
      // d k1r / dp = (p / a^4) / k1r
      const Eigen::Vector3d dk1 = w.cwiseQuotient(a2) / k1r;
      const Eigen::Vector3d gp = w / k1r - f / k1r * dk1;
      grad = axes * gp;
      return f;
    }
    constexpr double delta = 1e-3;
    const double rho = std::sqrt(p.x() * p.x() + p.y() * p.y() + delta * delta);
    const double q1 = rho - ringRadius, q2 = p.z();
    const double b1 = radii.x(), b2 = radii.z();
    const double w1 = q1 / (b1 * b1), w2 = q2 / (b2 * b2);
    const double k0sq = q1 * w1 + q2 * w2;
    const double k1r = std::sqrt(w1 * w1 + w2 * w2 + eta * eta);
    const double f = (k0sq - 1.0) / (2.0 * k1r);
    const double dk1q1 = w1 / (b1 * b1) / k1r, dk1q2 = w2 / (b2 * b2) / k1r;
    const double g1 = w1 / k1r - f / k1r * dk1q1;
    const double g2 = w2 / k1r - f / k1r * dk1q2;
    const Eigen::Vector3d gp(g1 * p.x() / rho, g1 * p.y() / rho, g2);
    grad = axes * gp;
    return f;
  }

  /// Axis-aligned box containing the primitive's zero set.
  Eigen::AlignedBox3d box() const {
    Eigen::Vector3d half;
    if (kind == Kind::Ellipsoid) {
      for (int i = 0; i < 3; ++i) half(i) = axes.row(i).cwiseProduct(radii.transpose()).norm();
    } else {
      const Eigen::Vector3d r(ringRadius + radii.x(), ringRadius + radii.x(), radii.z());
      for (int i = 0; i < 3; ++i) half(i) = axes.row(i).cwiseAbs().dot(r);
    }
    return Eigen::AlignedBox3d(center - half, center + half);
  }
};

Primitive ellipsoid(const Eigen::Vector3d& c, const Eigen::Vector3d& radii,
                    const Eigen::Matrix3d& axes = Eigen::Matrix3d::Identity()) {
  Primitive p;
  p.kind = Primitive::Kind::Ellipsoid;
  p.center = c;
  p.axes = axes;
  p.radii = radii;
  p.eta = 0.25 / radii.maxCoeff();
  return p;
}

Primitive torus(double R, double br, double bz) {
  Primitive p;
  p.kind = Primitive::Kind::Torus;
  p.ringRadius = R;
  p.radii = Eigen::Vector3d(br, br, bz);
  p.eta = 0.25 / std::max(br, bz);
  return p;
}

/// Rotation about y by angle (radians): maps z towards x for positive angles.
Eigen::Matrix3d rotY(double a) {
  return Eigen::AngleAxisd(a, Eigen::Vector3d::UnitY()).toRotationMatrix();
}

/// Frame whose local x axis is `t` (unit), local y the global y (t must lie in the x-z plane).
Eigen::Matrix3d frameAlongXZ(const Eigen::Vector3d& t) {
  Eigen::Matrix3d A;
  A.col(0) = t.normalized();
  A.col(1) = Eigen::Vector3d::UnitY();
  A.col(2) = A.col(0).cross(A.col(1));
  return A;
}

struct Ray {
  std::string name;
  Eigen::Vector3d origin, direction;  // parameter frame
};

/// Generator sweep in the parameter frame: stations along a quadratic Bezier A-C-B (or a circle of
/// radius `ringRadius` about z when `closedRing`), `ringSize` vertices per station.
struct SweepSpec {
  Eigen::Vector3d a = Eigen::Vector3d::Zero(), c = Eigen::Vector3d::Zero(), b = Eigen::Vector3d::Zero();
  Eigen::Vector3d reference = Eigen::Vector3d::UnitX();  // first ring direction (projected)
  int nStations = 5;
  int ringSize = 8;
  bool openStart = false;   // first station on the cut plane, no cap there
  bool closedRing = false;  // torus
  double ringRadius = 0;
  double ringPhase = 0;     // angle of the first ring vertex (radians)
};

struct ShapeDef {
  std::vector<Primitive> unite;     // smooth union (log-sum-exp, blend kUnion)
  std::vector<Primitive> subtract;  // then smoothly subtracted (blend kSubtract)
  double kUnion = 1.0, kSubtract = 1.0;
  bool open = false;
  double cut = -std::numeric_limits<double>::infinity();  // parameter frame
  int genus = 0;
  std::vector<Ray> landmarks;
  SweepSpec sweep;
};

// Random draws reproducible across platforms: mt19937_64's sequence is fixed by the standard; the
// conversion to [-1, 1] is ours.
struct Uniform {
  std::mt19937_64 engine;
  explicit Uniform(std::uint64_t seed) : engine(seed) {}
  double operator()() { return 2.0 * static_cast<double>(engine() >> 11) * 0x1.0p-53 - 1.0; }
};

/// Parameter table: nominal values, perturbed by the random draw.
class Params {
 public:
  Params(const ShapeVariation& v, Uniform* rng) : v_(v), rng_(rng) {}
  double operator()(const std::string& name, double nominal) {
    double value = nominal;
    if (rng_) value *= 1.0 + 0.5 * v_.amount * (*rng_)();
    list_.emplace_back(name, value);
    return value;
  }
  std::vector<std::pair<std::string, double>> list_;

 private:
  ShapeVariation v_;
  Uniform* rng_;
};

ShapeDef scaphoid(Params& P) {
  const double lenP = P("proximal_lobe_half_length", 7.0);
  const double widP = P("proximal_lobe_half_width", 5.6);
  const double hgtP = P("proximal_lobe_half_height", 5.0);
  const double lenD = P("distal_lobe_half_length", 7.5);
  const double widD = P("distal_lobe_half_width", 6.0);
  const double hgtD = P("distal_lobe_half_height", 5.4);
  const double half = P("lobe_center_offset", 5.5);
  const double bend = deg(P("bend_angle_deg", 40.0));
  const double tilt = deg(P("tilt_deg", 45.0));
  const double k = P("blend", 1.5);
  ShapeDef s;
  s.kUnion = k;
  // Chord direction e_c in the x-z plane tilted from z; bend normal e_b (concave side).
  const Eigen::Vector3d ec = rotY(tilt) * Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d eb = rotY(tilt) * Eigen::Vector3d::UnitX();
  const Eigen::Vector3d t1 = std::cos(bend / 2) * ec - std::sin(bend / 2) * eb;
  const Eigen::Vector3d t2 = std::cos(bend / 2) * ec + std::sin(bend / 2) * eb;
  const Eigen::Vector3d c1 = -half * ec, c2 = half * ec;
  s.unite.push_back(ellipsoid(c1, {lenP, hgtP, widP}, frameAlongXZ(t1)));
  s.unite.push_back(ellipsoid(c2, {lenD, hgtD, widD}, frameAlongXZ(t2)));
  const Eigen::Vector3d y = Eigen::Vector3d::UnitY();
  s.landmarks = {{"tip_proximal", c1, -t1},        {"tip_distal", c2, t2},
                 {"waist_concave", Eigen::Vector3d::Zero(), eb},
                 {"waist_convex", Eigen::Vector3d::Zero(), -eb},
                 {"waist_dorsal", Eigen::Vector3d::Zero(), y},
                 {"waist_palmar", Eigen::Vector3d::Zero(), -y}};
  // Sweep from near the proximal tip to near the distal tip; the end tangents are t1 and t2.
  s.sweep.a = c1 - 0.55 * lenP * t1;
  s.sweep.b = c2 + 0.55 * lenD * t2;
  // C: intersection of the lines a + s t1 and b - u t2 (they lie in the x-z plane).
  Eigen::Matrix<double, 3, 2> M;
  M.col(0) = t1;
  M.col(1) = t2;
  const Eigen::Vector2d su = M.colPivHouseholderQr().solve(s.sweep.b - s.sweep.a);
  s.sweep.c = s.sweep.a + su(0) * t1;
  s.sweep.reference = y;
  s.sweep.nStations = 6;
  return s;
}

ShapeDef lunate(Params& P) {
  const double ax = P("body_half_width", 8.0);    // radial-ulnar
  const double ay = P("body_half_depth", 9.5);    // dorsal-palmar
  const double az = P("body_half_height", 6.5);   // proximal-distal
  const double rs = P("fossa_radius", 8.0);
  const double zs = P("fossa_center_height", 10.5);
  const double k = P("blend", 0.8);
  ShapeDef s;
  s.kSubtract = k;
  s.unite.push_back(ellipsoid(Eigen::Vector3d::Zero(), {ax, ay, az}));
  s.subtract.push_back(ellipsoid(Eigen::Vector3d(0, 0, zs), {rs, rs, rs}));
  const double zc = 0.5 * (-az + (zs - rs));  // mid-thickness on the axis
  const Eigen::Vector3d o(0, 0, zc);
  const double hornZ = 0.62 * az - zc;        // aim just below the rim
  s.landmarks = {{"proximal_pole", o, -Eigen::Vector3d::UnitZ()},
                 {"distal_fossa", o, Eigen::Vector3d::UnitZ()},
                 {"horn_dorsal", o, Eigen::Vector3d(0, 0.68 * ay, hornZ).normalized()},
                 {"horn_palmar", o, Eigen::Vector3d(0, -0.68 * ay, hornZ).normalized()},
                 {"radial_side", o, Eigen::Vector3d::UnitX()},
                 {"ulnar_side", o, -Eigen::Vector3d::UnitX()}};
  s.sweep.a = Eigen::Vector3d(0, -0.8 * ay, zc);
  s.sweep.b = Eigen::Vector3d(0, 0.8 * ay, zc);
  s.sweep.c = 0.5 * (s.sweep.a + s.sweep.b);
  s.sweep.reference = Eigen::Vector3d::UnitX();
  s.sweep.nStations = 5;
  return s;
}

ShapeDef capitate(Params& P) {
  const double hr = P("head_radius", 5.5);
  const double hry = P("head_half_depth", 5.8);
  const double hz = P("head_center_z", -5.0);
  const double bx = P("body_half_width", 6.0);
  const double by = P("body_half_depth", 7.5);
  const double bz = P("body_half_length", 8.5);
  const double bcz = P("body_center_z", 5.5);
  const double bcy = P("body_dorsal_offset", 0.8);
  const double k = P("blend", 1.5);
  ShapeDef s;
  s.kUnion = k;
  const Eigen::Vector3d ch(0, 0, hz), cb(0, bcy, bcz);
  s.unite.push_back(ellipsoid(ch, {hr, hry, hr}));
  s.unite.push_back(ellipsoid(cb, {bx, by, bz}));
  const Eigen::Vector3d neck(0, 0, 0.5 * ((hz + hr) + (bcz - bz)));
  s.landmarks = {{"head_apex", ch, -Eigen::Vector3d::UnitZ()},
                 {"distal_base", cb, Eigen::Vector3d::UnitZ()},
                 {"neck_radial", neck, Eigen::Vector3d::UnitX()},
                 {"neck_ulnar", neck, -Eigen::Vector3d::UnitX()},
                 {"body_dorsal", cb, Eigen::Vector3d::UnitY()},
                 {"body_palmar", cb, -Eigen::Vector3d::UnitY()}};
  s.sweep.a = Eigen::Vector3d(0, 0, hz - 0.6 * hr);
  s.sweep.b = Eigen::Vector3d(0, bcy, bcz + 0.7 * bz);
  s.sweep.c = 0.5 * (s.sweep.a + s.sweep.b);
  s.sweep.reference = Eigen::Vector3d::UnitX();
  s.sweep.nStations = 5;
  return s;
}

ShapeDef torusShape(Params& P) {
  const double R = P("ring_radius", 9.0);
  const double br = P("tube_half_width", 3.5);
  const double bz = P("tube_half_height", 2.6);
  ShapeDef s;
  s.genus = 1;
  s.unite.push_back(torus(R, br, bz));
  const Eigen::Vector3d ex = Eigen::Vector3d::UnitX(), ey = Eigen::Vector3d::UnitY(),
                        ez = Eigen::Vector3d::UnitZ();
  s.landmarks = {{"outer_px", R * ex, ex},   {"outer_py", R * ey, ey},
                 {"inner_px", R * ex, -ex},  {"inner_nx", -R * ex, ex},
                 {"top_px", R * ex, ez},     {"bottom_py", R * ey, -ez}};
  s.sweep.closedRing = true;
  s.sweep.ringRadius = R;
  s.sweep.nStations = 8;
  s.sweep.ringSize = 4;
  s.sweep.ringPhase = kPi / 4;
  s.sweep.reference = ez;
  return s;
}

ShapeDef radius(Params& P) {
  const double sx = P("shaft_half_width", 10.5);
  const double sy = P("shaft_half_depth", 8.0);
  const double sz = P("shaft_half_length", 40.0);
  const double stop = P("shaft_top_z", 4.0);
  const double ex = P("epiphysis_half_width", 13.0);
  const double ey = P("epiphysis_half_depth", 10.0);
  const double ez = P("epiphysis_half_height", 7.0);
  const double ecx = P("epiphysis_center_x", 1.5);
  const double ecz = P("epiphysis_center_z", -3.0);
  const double yx = P("styloid_center_x", 10.0);
  const double yz = P("styloid_center_z", 1.0);
  const double yr = P("styloid_radius", 3.5);
  const double yh = P("styloid_half_height", 5.0);
  const double cut = P("cut_z", -22.0);
  const double k = P("blend", 2.0);
  ShapeDef s;
  s.kUnion = k;
  s.open = true;
  s.cut = cut;
  const Eigen::Vector3d ce(ecx, 0.05 * ey, ecz), cy(yx, 0, yz);
  s.unite.push_back(ellipsoid(Eigen::Vector3d(0, 0, stop - sz), {sx, sy, sz}));
  s.unite.push_back(ellipsoid(ce, {ex, ey, ez}));
  s.unite.push_back(ellipsoid(cy, {yr, 1.15 * yr, yh}));
  const Eigen::Vector3d shaft(0, 0, cut + 4.0);
  s.landmarks = {{"radial_styloid", cy, Eigen::Vector3d(0.3, 0, 1).normalized()},
                 {"distal_center", ce, Eigen::Vector3d::UnitZ()},
                 {"ulnar_corner", ce, Eigen::Vector3d(-1, 0, 0.6).normalized()},
                 {"dorsal_rim", ce, Eigen::Vector3d(0, 1, 0.5).normalized()},
                 {"shaft_radial", shaft, Eigen::Vector3d::UnitX()},
                 {"shaft_ulnar", shaft, -Eigen::Vector3d::UnitX()}};
  s.sweep.a = Eigen::Vector3d(0, 0, cut);
  s.sweep.b = Eigen::Vector3d(ecx, 0, ecz + 0.55 * ez);
  s.sweep.c = Eigen::Vector3d(0, 0, 0.5 * (cut + s.sweep.b.z()));
  s.sweep.reference = Eigen::Vector3d::UnitX();
  s.sweep.nStations = 5;
  s.sweep.openStart = true;
  return s;
}

// --- Shapes of the phantom wrist (docs/phantom.md, "Phantom wrist"). Closed carpals: blended
// ellipsoids; "ulna" and "metacarpal": open long-bone ends cut at low z like the radius.

ShapeDef triquetrum(Params& P) {
  const double rx = P("radial_lobe_half_width", 5.5);
  const double ry = P("radial_lobe_half_depth", 5.5);
  const double rz = P("radial_lobe_half_height", 6.0);
  const double rcx = P("radial_lobe_center_x", 2.0);
  const double ux = P("ulnar_lobe_half_width", 4.0);
  const double uy = P("ulnar_lobe_half_depth", 4.2);
  const double uz = P("ulnar_lobe_half_height", 4.5);
  const double ucx = P("ulnar_lobe_center_x", -4.0);
  const double ucz = P("ulnar_lobe_center_z", -1.5);
  const double k = P("blend", 1.2);
  ShapeDef s;
  s.kUnion = k;
  const Eigen::Vector3d cr(rcx, 0, 0), cu(ucx, 0, ucz);
  s.unite.push_back(ellipsoid(cr, {rx, ry, rz}));
  s.unite.push_back(ellipsoid(cu, {ux, uy, uz}));
  // The dorsal ridge (ligament attachments) runs radio-ulnarly; without it the two lobes are nearly
  // bodies of revolution about x and a rotation about x would barely change the surface.
  const double dh = P("dorsal_ridge_height", 1.4);
  if (dh > 0)
    s.unite.push_back(ellipsoid(Eigen::Vector3d(P("dorsal_ridge_center_x", -1.8), ry - 0.9, P("dorsal_ridge_center_z", 0.6)),
                                {P("dorsal_ridge_half_length", 3.5), dh, P("dorsal_ridge_half_width", 1.5)}));
  const Eigen::Vector3d mid = 0.5 * (cr + cu);
  s.landmarks = {{"radial_facet", cr, Eigen::Vector3d::UnitX()},
                 {"ulnar_tip", cu, -Eigen::Vector3d::UnitX()},
                 {"distal_facet", cr, Eigen::Vector3d::UnitZ()},
                 {"proximal_side", mid, -Eigen::Vector3d::UnitZ()},
                 {"dorsal_ridge", mid, Eigen::Vector3d::UnitY()},
                 {"pisiform_facet", mid, -Eigen::Vector3d::UnitY()}};
  s.sweep.a = cu - Eigen::Vector3d(0.55 * ux, 0, 0);
  s.sweep.b = cr + Eigen::Vector3d(0.55 * rx, 0, 0);
  s.sweep.c = 0.5 * (s.sweep.a + s.sweep.b);
  s.sweep.reference = Eigen::Vector3d::UnitZ();
  s.sweep.nStations = 5;
  return s;
}

ShapeDef pisiform(Params& P) {
  const double bx = P("body_half_width", 4.2);
  const double by = P("body_half_depth", 3.8);
  const double bz = P("body_half_height", 5.0);
  const double tr = P("tip_radius", 3.0);
  const double ty = P("tip_center_y", -1.8);
  const double tz = P("tip_center_z", 2.8);
  const double k = P("blend", 1.0);
  ShapeDef s;
  s.kUnion = k;
  const Eigen::Vector3d cb = Eigen::Vector3d::Zero(), ct(0, ty, tz);
  s.unite.push_back(ellipsoid(cb, {bx, by, bz}));
  s.unite.push_back(ellipsoid(ct, {tr, tr, tr}));
  // A palmar crest running proximo-distally, off the midline (the flexor carpi ulnaris insertion),
  // so that a rotation about the long axis changes the surface.
  const double ch = P("palmar_crest_height", 1.7);
  if (ch > 0)
    s.unite.push_back(ellipsoid(Eigen::Vector3d(P("palmar_crest_center_x", 1.6), -by + 0.8, P("palmar_crest_center_z", -0.5)),
                                {P("palmar_crest_half_width", 1.4), ch, P("palmar_crest_half_length", 3.2)}));
  s.landmarks = {{"proximal_pole", cb, -Eigen::Vector3d::UnitZ()},
                 {"distal_tip", ct, Eigen::Vector3d(0, -0.3, 1).normalized()},
                 {"triquetral_facet", cb, Eigen::Vector3d::UnitY()},
                 {"palmar_side", cb, -Eigen::Vector3d::UnitY()},
                 {"radial_side", cb, Eigen::Vector3d::UnitX()},
                 {"ulnar_side", cb, -Eigen::Vector3d::UnitX()}};
  s.sweep.a = Eigen::Vector3d(0, 0, -0.6 * bz);
  s.sweep.b = Eigen::Vector3d(0, 0.7 * ty, tz + 0.4 * tr);
  s.sweep.c = 0.5 * (s.sweep.a + s.sweep.b);
  s.sweep.reference = Eigen::Vector3d::UnitX();
  s.sweep.nStations = 5;
  return s;
}

ShapeDef trapezium(Params& P) {
  const double bx = P("body_half_width", 7.0);
  const double by = P("body_half_depth", 6.0);
  const double bz = P("body_half_height", 6.0);
  const double tx = P("tubercle_half_width", 3.0);
  const double ty = P("tubercle_half_depth", 3.5);
  const double tz = P("tubercle_half_height", 4.5);
  const double tcx = P("tubercle_center_x", 1.0);
  const double tcy = P("tubercle_center_y", -5.0);
  const double k = P("blend", 1.2);
  ShapeDef s;
  s.kUnion = k;
  const Eigen::Vector3d cb = Eigen::Vector3d::Zero(), ct(tcx, tcy, 0.5);
  s.unite.push_back(ellipsoid(cb, {bx, by, bz}));
  s.unite.push_back(ellipsoid(ct, {tx, ty, tz}));
  s.landmarks = {{"distal_saddle", cb, Eigen::Vector3d(0.3, 0, 1).normalized()},
                 {"proximal_facet", cb, -Eigen::Vector3d::UnitZ()},
                 {"tubercle", ct, -Eigen::Vector3d::UnitY()},
                 {"dorsal_side", cb, Eigen::Vector3d::UnitY()},
                 {"radial_side", cb, Eigen::Vector3d::UnitX()},
                 {"ulnar_facet", cb, -Eigen::Vector3d::UnitX()}};
  s.sweep.a = Eigen::Vector3d(-0.6 * bx, 0, 0);
  s.sweep.b = Eigen::Vector3d(0.6 * bx, 0, 0);
  s.sweep.c = Eigen::Vector3d::Zero();
  s.sweep.reference = Eigen::Vector3d::UnitY();
  s.sweep.nStations = 5;
  return s;
}

ShapeDef trapezoid(Params& P) {
  const double dx = P("dorsal_half_width", 5.0);
  const double dy = P("dorsal_half_depth", 4.2);
  const double dz = P("dorsal_half_height", 5.0);
  const double dcy = P("dorsal_center_y", 2.5);
  const double px = P("palmar_half_width", 3.6);
  const double py = P("palmar_half_depth", 3.6);
  const double pz = P("palmar_half_height", 4.0);
  const double pcy = P("palmar_center_y", -3.0);
  const double pcx = P("palmar_center_x", 0.8);
  const double k = P("blend", 1.0);
  ShapeDef s;
  s.kUnion = k;
  const Eigen::Vector3d cd(0, dcy, 0), cp(pcx, pcy, 0);
  s.unite.push_back(ellipsoid(cd, {dx, dy, dz}));
  s.unite.push_back(ellipsoid(cp, {px, py, pz}));
  // A dorsal ridge running radio-ulnarly on the radial half: the dorsal body alone is a body of
  // revolution about the dorso-palmar axis (dx == dz), so a rotation about it would be invisible.
  const double rh = P("dorsal_ridge_height", 1.8);
  if (rh > 0)
    s.unite.push_back(ellipsoid(Eigen::Vector3d(P("dorsal_ridge_center_x", 2.0), dcy + dy - 0.9, P("dorsal_ridge_center_z", 1.2)),
                                {P("dorsal_ridge_half_length", 3.0), rh, P("dorsal_ridge_half_width", 1.5)}));
  const Eigen::Vector3d mid = 0.5 * (cd + cp);
  s.landmarks = {{"dorsal_side", cd, Eigen::Vector3d::UnitY()},
                 {"palmar_tip", cp, -Eigen::Vector3d::UnitY()},
                 {"proximal_facet", cd, -Eigen::Vector3d::UnitZ()},
                 {"distal_facet", cd, Eigen::Vector3d::UnitZ()},
                 {"radial_facet", mid, Eigen::Vector3d::UnitX()},
                 {"ulnar_facet", mid, -Eigen::Vector3d::UnitX()}};
  s.sweep.a = cp - Eigen::Vector3d(0, 0.55 * py, 0);
  s.sweep.b = cd + Eigen::Vector3d(0, 0.55 * dy, 0);
  s.sweep.c = 0.5 * (s.sweep.a + s.sweep.b);
  s.sweep.reference = Eigen::Vector3d::UnitX();
  s.sweep.nStations = 5;
  return s;
}

ShapeDef hamate(Params& P) {
  const double bx = P("body_half_width", 6.0);
  const double by = P("body_half_depth", 7.0);
  const double bz = P("body_half_height", 8.0);
  const double ax = P("apex_half_width", 4.0);
  const double ay = P("apex_half_depth", 4.5);
  const double az = P("apex_half_height", 5.0);
  const double acx = P("apex_center_x", 1.0);
  const double acz = P("apex_center_z", -6.5);
  const double hx = P("hook_half_width", 2.2);
  const double hy = P("hook_half_depth", 4.0);
  const double hz = P("hook_half_height", 3.5);
  const double hcx = P("hook_center_x", 1.5);
  const double hcy = P("hook_center_y", -6.5);
  const double hcz = P("hook_center_z", 3.0);
  const double k = P("blend", 1.0);
  ShapeDef s;
  s.kUnion = k;
  const Eigen::Vector3d cb = Eigen::Vector3d::Zero(), ca(acx, 0, acz), ch(hcx, hcy, hcz);
  s.unite.push_back(ellipsoid(cb, {bx, by, bz}));
  s.unite.push_back(ellipsoid(ca, {ax, ay, az}));
  s.unite.push_back(ellipsoid(ch, {hx, hy, hz}));
  s.landmarks = {{"proximal_apex", ca, -Eigen::Vector3d::UnitZ()},
                 {"distal_base", cb, Eigen::Vector3d::UnitZ()},
                 {"hook_tip", ch, -Eigen::Vector3d::UnitY()},
                 {"dorsal_side", cb, Eigen::Vector3d::UnitY()},
                 {"radial_facet", cb, Eigen::Vector3d::UnitX()},
                 {"ulnar_side", cb, -Eigen::Vector3d::UnitX()}};
  s.sweep.a = ca - Eigen::Vector3d(0, 0, 0.55 * az);
  s.sweep.b = cb + Eigen::Vector3d(0, 0, 0.6 * bz);
  s.sweep.c = 0.5 * (s.sweep.a + s.sweep.b);
  s.sweep.reference = Eigen::Vector3d::UnitX();
  s.sweep.nStations = 5;
  return s;
}

ShapeDef ulna(Params& P) {
  const double sx = P("shaft_half_width", 5.5);
  const double sy = P("shaft_half_depth", 5.5);
  const double sz = P("shaft_half_length", 40.0);
  const double stop = P("shaft_top_z", 2.0);
  const double hx = P("head_half_width", 8.0);
  const double hy = P("head_half_depth", 8.0);
  const double hz = P("head_half_height", 6.0);
  const double hcz = P("head_center_z", -3.0);
  const double yx = P("styloid_center_x", -5.0);
  const double yy = P("styloid_center_y", 2.0);
  const double yz = P("styloid_center_z", 1.0);
  const double yr = P("styloid_radius", 3.0);
  const double yh = P("styloid_half_height", 4.5);
  const double cut = P("cut_z", -22.0);
  const double k = P("blend", 1.5);
  ShapeDef s;
  s.kUnion = k;
  s.open = true;
  s.cut = cut;
  const Eigen::Vector3d ch(0, 0, hcz), cy(yx, yy, yz);
  s.unite.push_back(ellipsoid(Eigen::Vector3d(0, 0, stop - sz), {sx, sy, sz}));
  s.unite.push_back(ellipsoid(ch, {hx, hy, hz}));
  s.unite.push_back(ellipsoid(cy, {yr, 1.15 * yr, yh}));
  const Eigen::Vector3d shaft(0, 0, cut + 4.0);
  s.landmarks = {{"ulnar_styloid", cy, Eigen::Vector3d(-0.3, 0, 1).normalized()},
                 {"head_distal", ch, Eigen::Vector3d::UnitZ()},
                 {"head_radial", ch, Eigen::Vector3d::UnitX()},
                 {"head_dorsal", ch, Eigen::Vector3d::UnitY()},
                 {"shaft_radial", shaft, Eigen::Vector3d::UnitX()},
                 {"shaft_ulnar", shaft, -Eigen::Vector3d::UnitX()}};
  s.sweep.a = Eigen::Vector3d(0, 0, cut);
  s.sweep.b = Eigen::Vector3d(0, 0, hcz + 0.55 * hz);
  s.sweep.c = Eigen::Vector3d(0, 0, 0.5 * (cut + s.sweep.b.z()));
  s.sweep.reference = Eigen::Vector3d::UnitX();
  s.sweep.nStations = 5;
  s.sweep.openStart = true;
  return s;
}

/// A metacarpal base. Shape frame: z from the shaft towards the base (proximal in the hand), y
/// dorsal, x ulnar for a right hand (the anatomical frame turned 180 degrees about y), so that the
/// cut through the shaft lies at low z as for the radius.
ShapeDef metacarpal(Params& P) {
  const double bx = P("base_half_width", 7.0);
  const double by = P("base_half_depth", 6.5);
  const double bz = P("base_half_height", 5.0);
  const double sx = P("shaft_half_width", 4.0);
  const double sy = P("shaft_half_depth", 3.8);
  const double sz = P("shaft_half_length", 30.0);
  const double stop = P("shaft_top_z", 4.0);
  const double cut = P("cut_z", -16.0);
  const double k = P("blend", 1.5);
  // A dorsal tubercle off the axis (like the insertion tubercles of real bases): without it the
  // base is nearly symmetric about its shaft and a scan does not fix its roll.
  const double tx = P("tubercle_center_x", 2.5);
  const double ty = P("tubercle_center_y", 3.6);
  const double tz = P("tubercle_center_z", -3.0);
  const double tr = P("tubercle_radius", 2.4);
  ShapeDef s;
  s.kUnion = k;
  s.open = true;
  s.cut = cut;
  const Eigen::Vector3d cb = Eigen::Vector3d::Zero();
  s.unite.push_back(ellipsoid(Eigen::Vector3d(0, 0, stop - sz), {sx, sy, sz}));
  s.unite.push_back(ellipsoid(cb, {bx, by, bz}));
  s.unite.push_back(ellipsoid(Eigen::Vector3d(tx, ty, tz), {tr, tr, 1.3 * tr}));
  const Eigen::Vector3d shaft(0, 0, cut + 4.0);
  s.landmarks = {{"base_apex", cb, Eigen::Vector3d::UnitZ()},
                 {"base_dorsal", cb, Eigen::Vector3d::UnitY()},
                 {"base_palmar", cb, -Eigen::Vector3d::UnitY()},
                 {"base_side_px", cb, Eigen::Vector3d::UnitX()},
                 {"base_side_nx", cb, -Eigen::Vector3d::UnitX()},
                 {"shaft_dorsal", shaft, Eigen::Vector3d::UnitY()}};
  s.sweep.a = Eigen::Vector3d(0, 0, cut);
  s.sweep.b = Eigen::Vector3d(0, 0, 0.55 * bz);
  s.sweep.c = Eigen::Vector3d(0, 0, 0.5 * (cut + s.sweep.b.z()));
  s.sweep.reference = Eigen::Vector3d::UnitX();
  s.sweep.nStations = 5;
  s.sweep.openStart = true;
  return s;
}

const std::vector<std::string> kNames = {"scaphoid",  "lunate",    "capitate", "torus",
                                          "radius",    "triquetrum", "pisiform", "trapezium",
                                          "trapezoid", "hamate",    "ulna",     "metacarpal"};

std::string joinedNames(const std::vector<std::string>& names) {
  std::string s;
  for (std::size_t i = 0; i < names.size(); ++i) s += (i ? ", " : "") + names[i];
  return s;
}

/// Stable log-sum-exp smooth minimum (sign = -1) or maximum (sign = +1) of values with gradients.
double logSumExp(const double* f, const Eigen::Vector3d* g, int n, double k, double sign,
                 Eigen::Vector3d& grad) {
  double m = sign * f[0];
  for (int i = 1; i < n; ++i) m = std::max(m, sign * f[i]);
  double sum = 0;
  grad.setZero();
  for (int i = 0; i < n; ++i) {
    const double w = std::exp((sign * f[i] - m) / k);
    sum += w;
    grad += w * g[i];
  }
  grad /= sum;
  return sign * (m + k * std::log(sum));
}

}  // namespace

// -----------------------------------------------------------------------------------------------

struct PhantomShape::Impl {
  std::string name;
  ShapeVariation variation;
  std::vector<std::pair<std::string, double>> parameters;
  ShapeDef def;
  Eigen::Vector3d D = Eigen::Vector3d::Ones();  // parameter frame -> shape frame, x = D p
  double g = 1.0;                               // F = g * F_param(p), g = geometric mean of D
  Eigen::AlignedBox3d box;
  double cut = -std::numeric_limits<double>::infinity();
  std::vector<PhantomLandmark> landmarks;
  // Surface seeds for the global closest-point search (built on first use).
  mutable std::once_flag seedsOnce;
  mutable Eigen::MatrixX3d seeds;

  double eval(const Eigen::Vector3d& x, Eigen::Vector3d& grad) const {
    const Eigen::Vector3d p = x.cwiseQuotient(D);
    constexpr int kMax = 4;
    double f[kMax];
    Eigen::Vector3d gr[kMax];
    const int nu = static_cast<int>(def.unite.size());
    for (int i = 0; i < nu; ++i) f[i] = def.unite[i].eval(p, gr[i]);
    double F;
    Eigen::Vector3d G;
    if (nu == 1) {
      F = f[0];
      G = gr[0];
    } else {
      F = logSumExp(f, gr, nu, def.kUnion, -1.0, G);
    }
    if (!def.subtract.empty()) {
      f[0] = F;
      gr[0] = G;
      const int ns = static_cast<int>(def.subtract.size());
      for (int j = 0; j < ns; ++j) {
        f[j + 1] = -def.subtract[j].eval(p, gr[j + 1]);
        gr[j + 1] = -gr[j + 1];
      }
      F = logSumExp(f, gr, ns + 1, def.kSubtract, 1.0, G);
    }
    grad = g * G.cwiseQuotient(D);
    return g * F;
  }
  double eval(const Eigen::Vector3d& x) const {
    Eigen::Vector3d gr;
    return eval(x, gr);
  }
};

namespace {

/// Damped Newton along the gradient onto F = 0 in N dimensions; `fg(y, grad)` returns F.
template <int N, typename FG>
bool gradientFoot(const FG& fg, Eigen::Matrix<double, N, 1>& y, double maxStep) {
  using Vec = Eigen::Matrix<double, N, 1>;
  Vec g;
  double f = fg(y, g);
  for (int it = 0; it < 200; ++it) {
    if (std::abs(f) < 1e-15) return true;
    const double gg = g.squaredNorm();
    if (!(gg > 1e-30)) return false;
    Vec step = -f / gg * g;
    const double len = step.norm();
    if (len > maxStep) step *= maxStep / len;
    bool accepted = false;
    for (int h = 0; h < 60; ++h) {
      const Vec yt = y + step;
      Vec gt;
      const double ft = fg(yt, gt);
      if (std::abs(ft) < std::abs(f)) {
        y = yt;
        f = ft;
        g = gt;
        accepted = true;
        break;
      }
      step *= 0.5;
    }
    if (!accepted) return std::abs(f) < 1e-12;
    if (step.norm() < 1e-16 * (1.0 + y.norm())) return std::abs(f) < 1e-12;
  }
  return std::abs(f) < 1e-12;
}

template <int N>
struct ClosestResult {
  Eigen::Matrix<double, N, 1> y;
  int iterations = 0;
  bool converged = false;
};

/// Closest point to x on {F = 0} in N dimensions, from the feasible start foot(start): Newton on the
/// zero set in tangent coordinates with the Hessian of the Lagrangian, I + lambda Hess F (Hess F by
/// central differences of the analytic gradient), eigenvalues taken by absolute value (>= 0.1) so
/// every step descends; each trial point is re-projected onto F = 0 and accepted when the distance
/// does not grow. Converged when the tangential residual x-y (minus its normal part) is < 1e-12 mm.
template <int N, typename FG>
ClosestResult<N> closestOnZeroSet(const FG& fg, const Eigen::Matrix<double, N, 1>& x,
                                  const Eigen::Matrix<double, N, 1>& start, double maxStep) {
  using Vec = Eigen::Matrix<double, N, 1>;
  using Tan = Eigen::Matrix<double, N, N - 1>;
  using Red = Eigen::Matrix<double, N - 1, N - 1>;
  ClosestResult<N> res;
  res.y = start;
  if (!gradientFoot<N>(fg, res.y, maxStep)) return res;
  Vec& y = res.y;
  // Tangential residual e = (y - x) + lambda grad F with e . grad F = 0.
  auto residual = [&](const Vec& yy, Vec& g, double& lambda) {
    fg(yy, g);
    const Vec r = yy - x;
    lambda = -r.dot(g) / g.squaredNorm();
    return Vec(r + lambda * g);
  };
  auto tolerance = [&](double dist) { return 1e-13 * (1.0 + dist); };
  Vec g;
  double lambda;
  Vec e = residual(y, g, lambda);
  for (int it = 0; it < 100; ++it) {
    res.iterations = it + 1;
    const double dist = (y - x).norm();
    if (e.norm() <= tolerance(dist)) {
      res.converged = true;
      return res;
    }
    Eigen::Matrix<double, N, N> H;
    const double eps = 1e-5;
    for (int i = 0; i < N; ++i) {
      Vec yp = y, ym = y, gp, gm;
      yp(i) += eps;
      ym(i) -= eps;
      fg(yp, gp);
      fg(ym, gm);
      H.col(i) = (gp - gm) / (2 * eps);
    }
    const Eigen::Matrix<double, N, N> A =
        Eigen::Matrix<double, N, N>::Identity() + lambda * 0.5 * (H + H.transpose());
    const Vec n = g.normalized();
    Tan T;
    if constexpr (N == 3) {
      T.col(0) = n.unitOrthogonal();
      T.col(1) = n.cross(Vec(T.col(0)));
    } else {
      T.col(0) = Vec(-n(1), n(0));
    }
    const Red Hr = T.transpose() * A * T;
    const Eigen::Matrix<double, N - 1, 1> b = -(T.transpose() * e);
    const Eigen::SelfAdjointEigenSolver<Red> eig(Hr);
    Eigen::Matrix<double, N - 1, 1> coeff = eig.eigenvectors().transpose() * b;
    for (int i = 0; i < N - 1; ++i) coeff(i) /= std::max(std::abs(eig.eigenvalues()(i)), 0.1);
    Vec step = T * (eig.eigenvectors() * coeff);
    if (!step.allFinite()) step = -e;
    const double len = step.norm();
    if (len > maxStep) step *= maxStep / len;
    bool accepted = false;
    double tau = 1.0;
    for (int h = 0; h < 50 && !accepted; ++h, tau *= 0.5) {
      Vec yt = y + tau * step;
      if (!gradientFoot<N>(fg, yt, maxStep)) continue;
      const double dt = (yt - x).norm();
      Vec gt;
      double lt;
      const Vec et = residual(yt, gt, lt);
      if (dt < dist || (dt <= dist + 1e-12 * (1.0 + dist) && et.norm() < e.norm())) {
        const bool tiny = (yt - y).norm() <= 1e-15 * (1.0 + y.norm());
        y = yt;
        g = gt;
        lambda = lt;
        e = et;
        accepted = true;
        if (tiny) {
          res.converged = e.norm() <= 1e-9 * (1.0 + dt);
          return res;
        }
      }
    }
    if (!accepted) {  // no descent left: a numerical minimum
      res.converged = e.norm() <= 1e-9 * (1.0 + dist);
      return res;
    }
  }
  res.converged = e.norm() <= 1e-9 * (1.0 + (y - x).norm());
  return res;
}

}  // namespace

// --- PhantomShape ------------------------------------------------------------------------------

const std::string& PhantomShape::name() const { return impl_->name; }
const ShapeVariation& PhantomShape::variation() const { return impl_->variation; }
const std::vector<std::pair<std::string, double>>& PhantomShape::parameters() const {
  return impl_->parameters;
}
const Eigen::Vector3d& PhantomShape::axisScales() const { return impl_->D; }
bool PhantomShape::isOpen() const { return impl_->def.open; }
double PhantomShape::cutHeight() const { return impl_->cut; }
int PhantomShape::genus() const { return impl_->def.genus; }
int PhantomShape::nBoundaryLoops() const { return impl_->def.open ? 1 : 0; }
const Eigen::AlignedBox3d& PhantomShape::boundingBox() const { return impl_->box; }

double PhantomShape::value(const Eigen::Vector3d& x) const { return impl_->eval(x); }
Eigen::Vector3d PhantomShape::gradient(const Eigen::Vector3d& x) const {
  Eigen::Vector3d g;
  impl_->eval(x, g);
  return g;
}
double PhantomShape::valueAndGradient(const Eigen::Vector3d& x, Eigen::Vector3d& gradient) const {
  return impl_->eval(x, gradient);
}
bool PhantomShape::isInside(const Eigen::Vector3d& x) const {
  return impl_->eval(x) < 0 && (!impl_->def.open || x.z() > impl_->cut);
}

Eigen::Vector3d PhantomShape::projectAlongGradient(const Eigen::Vector3d& x) const {
  Eigen::Vector3d y = x;
  auto fg = [&](const Eigen::Vector3d& p, Eigen::Vector3d& g) { return impl_->eval(p, g); };
  if (!gradientFoot<3>(fg, y, 0.25 * impl_->box.diagonal().norm()))
    CARPUS_ASSERT(false, name(), ": gradient projection did not converge from (", x.transpose(), ")");
  return y;
}

Eigen::Vector3d PhantomShape::projectInPlane(const Eigen::Vector3d& x,
                                             const Eigen::Vector3d& planeNormal) const {
  const Eigen::Vector3d n = planeNormal.normalized();
  const Eigen::Vector3d u = n.unitOrthogonal(), v = n.cross(u);
  auto fg = [&](const Eigen::Vector2d& st, Eigen::Vector2d& g) {
    Eigen::Vector3d g3;
    const double f = impl_->eval(x + st(0) * u + st(1) * v, g3);
    g = Eigen::Vector2d(g3.dot(u), g3.dot(v));
    return f;
  };
  Eigen::Vector2d st = Eigen::Vector2d::Zero();
  if (!gradientFoot<2>(fg, st, 0.25 * impl_->box.diagonal().norm()))
    CARPUS_ASSERT(false, name(), ": in-plane projection did not converge from (", x.transpose(), ")");
  return x + st(0) * u + st(1) * v;
}

TruthProjection PhantomShape::projectToTruth(const Eigen::Vector3d& x) const {
  const Impl& I = *impl_;
  // Seeds: vertices of a 0.8 mm truth mesh, one per occupied 1 mm cell (any surface point is within
  // ~2.5 mm of a seed).
  // Isolated: the mesh's parallel loops must not pick up an outer task that would re-enter here.
  std::call_once(I.seedsOnce, [&] { tbb::this_task_arena::isolate([&] {
    const PolygonMesh M = truthMesh(*this, 0.8);
    std::unordered_map<std::int64_t, int> cell;
    std::vector<int> keep;
    for (int v = 0; v < M.nVertices(); ++v) {
      const Eigen::Vector3d c = (M.vertices.row(v).transpose() - I.box.min()).array().floor();
      const std::int64_t key = (static_cast<std::int64_t>(c.x()) * 4096 + static_cast<std::int64_t>(c.y())) * 4096 +
                               static_cast<std::int64_t>(c.z());
      if (cell.emplace(key, v).second) keep.push_back(v);
    }
    I.seeds.resize(static_cast<Eigen::Index>(keep.size()), 3);
    for (std::size_t i = 0; i < keep.size(); ++i) I.seeds.row(static_cast<Eigen::Index>(i)) = M.vertices.row(keep[i]);
  }); });
  constexpr double kSeedGap = 2.5;  // mm, bound on the distance from a surface point to its nearest seed

  TruthProjection out;
  const double maxStep = 0.25 * I.box.diagonal().norm();
  auto fg = [&](const Eigen::Vector3d& p, Eigen::Vector3d& g) { return I.eval(p, g); };
  const double fx = I.eval(x);
  int iterations = 0;
  // A candidate foot; for the open shape a foot below the cut is replaced by the closest point on
  // the boundary curve {F = 0, z = cut} (computed once).
  struct Candidate {
    Eigen::Vector3d y;
    bool converged = false, onBoundary = false;
  };
  std::optional<Candidate> boundary;
  auto candidate = [&](const ClosestResult<3>& r) {
    iterations += r.iterations;
    if (!(I.def.open && r.y.z() < I.cut)) return Candidate{r.y, r.converged, false};
    if (!boundary) {
      const double zc = I.cut;
      auto fg2 = [&](const Eigen::Vector2d& st, Eigen::Vector2d& g) {
        Eigen::Vector3d g3;
        const double f = I.eval(Eigen::Vector3d(st(0), st(1), zc), g3);
        g = g3.head<2>();
        return f;
      };
      const Eigen::Vector2d xp(x.x(), x.y());
      const ClosestResult<2> r2 = closestOnZeroSet<2>(fg2, xp, xp, maxStep);
      iterations += r2.iterations;
      boundary = Candidate{Eigen::Vector3d(r2.y(0), r2.y(1), zc), r2.converged, true};
    }
    return *boundary;
  };
  // Local solve from the gradient foot, then from every seed that could be closer and lies in
  // another basin (more than 3 mm from the feet found so far); the closest converged foot wins.
  const ClosestResult<3> first = closestOnZeroSet<3>(fg, x, x, maxStep);
  Candidate best = candidate(first);
  double bestDist = (best.y - x).norm();
  const Eigen::VectorXd d2 = (I.seeds.rowwise() - x.transpose()).rowwise().squaredNorm();
  const double reach = std::sqrt(d2.minCoeff()) + kSeedGap;
  std::vector<Eigen::Vector3d> feet{first.y, best.y};
  for (int round = 0; round < 6; ++round) {
    Eigen::Index pick = -1;
    double pickD = 1e300;
    for (Eigen::Index i = 0; i < I.seeds.rows(); ++i) {
      if (d2(i) > reach * reach || d2(i) >= pickD) continue;
      const Eigen::Vector3d sd = I.seeds.row(i).transpose();
      bool far = true;
      for (const auto& f : feet) far = far && (sd - f).squaredNorm() > 9.0;
      if (far) {
        pick = i;
        pickD = d2(i);
      }
    }
    if (pick < 0) break;
    const Eigen::Vector3d start = I.seeds.row(pick).transpose();
    const ClosestResult<3> r = closestOnZeroSet<3>(fg, x, start, maxStep);
    const Candidate c = candidate(r);
    feet.push_back(start);
    feet.push_back(r.y);
    const double d = (c.y - x).norm();
    if (d < bestDist - 1e-12 || (!best.converged && c.converged && d <= bestDist + 1e-12)) {
      best = c;
      bestDist = d;
    }
  }
  const Eigen::Vector3d y = best.y;
  const bool converged = best.converged;
  out.onBoundary = best.onBoundary;
  Eigen::Vector3d g;
  I.eval(y, g);
  out.point = y;
  out.normal = g.normalized();
  out.iterations = iterations;
  const double d = (x - y).norm();
  out.signedDistance = fx < 0 ? -d : (fx > 0 ? d : 0.0);
  out.status = (converged && std::abs(I.eval(y)) < 1e-10) ? Status::Success : Status::NoConvergence;
  return out;
}

Eigen::Vector3d PhantomShape::closestPointOnTruth(const Eigen::Vector3d& x) const {
  return projectToTruth(x).point;
}

double PhantomShape::signedDistanceToTruth(const Eigen::Vector3d& x) const {
  return projectToTruth(x).signedDistance;
}

std::optional<Eigen::Vector3d> PhantomShape::firstHit(const Eigen::Vector3d& origin,
                                                      const Eigen::Vector3d& direction) const {
  const Eigen::Vector3d d = direction.normalized();
  if (!(impl_->eval(origin) < 0)) return std::nullopt;
  const double maxLen = 2.0 * impl_->box.diagonal().norm();
  const double step = 0.05;
  double s0 = 0, s1 = 0;
  double f1 = impl_->eval(origin);
  while (f1 < 0) {
    s0 = s1;
    s1 += step;
    if (s1 > maxLen) return std::nullopt;
    f1 = impl_->eval(origin + s1 * d);
  }
  // Safeguarded Newton on [s0, s1] with F(s0) < 0 <= F(s1).
  double lo = s0, hi = s1, s = 0.5 * (s0 + s1);
  for (int it = 0; it < 100; ++it) {
    Eigen::Vector3d g;
    const double f = impl_->eval(origin + s * d, g);
    if (f == 0) break;
    if (f < 0) lo = s; else hi = s;
    const double df = g.dot(d);
    double sn = (df != 0) ? s - f / df : 0.5 * (lo + hi);
    if (!(sn > lo && sn < hi)) sn = 0.5 * (lo + hi);
    if (std::abs(sn - s) < 1e-16 * (1 + s) || hi - lo < 1e-15) {
      s = sn;
      break;
    }
    s = sn;
  }
  return Eigen::Vector3d(origin + s * d);
}

double PhantomShape::support(const Eigen::Vector3d& axisIn) const {
  const Eigen::Vector3d a = axisIn.normalized();
  // Best vertex of a coarse truth mesh, then the fixed point y <- closest(y + s a), whose limit has
  // its normal along a (or lies on the boundary curve at its extreme).
  const PolygonMesh M = truthMesh(*this, 0.6);
  Eigen::Index best = 0;
  (M.vertices * a).maxCoeff(&best);
  Eigen::Vector3d y = M.vertices.row(best).transpose();
  const double s = 0.5 * impl_->box.diagonal().norm();
  for (int it = 0; it < 500; ++it) {
    const Eigen::Vector3d yn = closestPointOnTruth(y + s * a);
    const double change = (yn - y).norm();
    y = yn;
    if (change < 1e-12) break;
  }
  return a.dot(y);
}

const std::vector<PhantomLandmark>& PhantomShape::landmarks() const { return impl_->landmarks; }

const Eigen::Vector3d& PhantomShape::landmark(const std::string& name) const {
  for (const auto& l : impl_->landmarks)
    if (l.name == name) return l.position;
  std::vector<std::string> names;
  for (const auto& l : impl_->landmarks) names.push_back(l.name);
  CARPUS_THROW_INPUT(impl_->name, ": unknown landmark '", name, "'; landmarks: ", joinedNames(names));
}

const std::vector<std::string>& phantomShapeNames() { return kNames; }

PhantomShape makeShape(const std::string& name, const ShapeVariation& v) {
  if (std::find(kNames.begin(), kNames.end(), name) == kNames.end())
    CARPUS_THROW_INPUT("unknown phantom shape '", name, "'; known shapes: ", joinedNames(kNames));
  if (!(std::isfinite(v.scale) && v.scale > 0))
    CARPUS_THROW_INPUT("phantom ", name, ": variation.scale is ", v.scale, "; expected a finite value > 0");
  for (int i = 0; i < 3; ++i)
    if (!(v.proportions(i) >= 0.5 && v.proportions(i) <= 2.0))
      CARPUS_THROW_INPUT("phantom ", name, ": variation.proportions(", i, ") is ", v.proportions(i),
                         "; expected a value in [0.5, 2]");
  if (!(v.amount >= 0 && v.amount <= 0.3))
    CARPUS_THROW_INPUT("phantom ", name, ": variation.amount is ", v.amount, "; expected a value in [0, 0.3]");

  auto impl = std::make_shared<PhantomShape::Impl>();
  impl->name = name;
  impl->variation = v;
  std::optional<Uniform> rng;
  if (v.seed != 0) rng.emplace(v.seed);
  Eigen::Vector3d stretch = Eigen::Vector3d::Ones();
  if (rng)
    for (int i = 0; i < 3; ++i) stretch(i) = 1.0 + v.amount * (*rng)();
  Params P(v, rng ? &*rng : nullptr);
  if (name == "scaphoid") impl->def = scaphoid(P);
  else if (name == "lunate") impl->def = lunate(P);
  else if (name == "capitate") impl->def = capitate(P);
  else if (name == "torus") impl->def = torusShape(P);
  else if (name == "radius") impl->def = radius(P);
  else if (name == "triquetrum") impl->def = triquetrum(P);
  else if (name == "pisiform") impl->def = pisiform(P);
  else if (name == "trapezium") impl->def = trapezium(P);
  else if (name == "trapezoid") impl->def = trapezoid(P);
  else if (name == "hamate") impl->def = hamate(P);
  else if (name == "ulna") impl->def = ulna(P);
  else impl->def = metacarpal(P);
  impl->parameters = P.list_;
  impl->D = v.scale * v.proportions.cwiseProduct(stretch);
  impl->g = std::cbrt(impl->D.prod());
  impl->cut = impl->def.open ? impl->D.z() * impl->def.cut : -std::numeric_limits<double>::infinity();

  // Bounding box: the union of the primitive boxes, grown by the blend's outward shift (k log n)
  // and a margin, mapped by D; the open shape starts at the cut.
  Eigen::AlignedBox3d box;
  for (const auto& p : impl->def.unite) box.extend(p.box());
  const double grow = impl->def.kUnion * std::log(static_cast<double>(impl->def.unite.size())) + 0.5;
  box.min().array() -= grow;
  box.max().array() += grow;
  box = Eigen::AlignedBox3d(box.min().cwiseProduct(impl->D), box.max().cwiseProduct(impl->D));
  if (impl->def.open) box.min().z() = impl->cut;
  impl->box = box;

  const PhantomShape shape(impl);
  for (const Ray& r : impl->def.landmarks) {
    const auto hit = shape.firstHit(r.origin.cwiseProduct(impl->D), r.direction.cwiseProduct(impl->D));
    CARPUS_ASSERT(hit.has_value(), name, ": landmark ", r.name, " ray misses the surface");
    impl->landmarks.push_back({r.name, *hit});
  }
  return shape;
}

// --- generator polyhedron ----------------------------------------------------------------------

PolygonMesh phantomGenerator(const PhantomShape& shape) {
  const SweepSpec& sw = shape.impl_->def.sweep;
  const Eigen::Vector3d D = shape.axisScales();
  const int S = sw.nStations, K = sw.ringSize;
  std::vector<Eigen::Vector3d> pts;
  std::vector<Eigen::Vector3d> centers, tangents;
  for (int i = 0; i < S; ++i) {
    Eigen::Vector3d P, T;
    if (sw.closedRing) {
      const double phi = 2 * kPi * i / S;
      P = sw.ringRadius * Eigen::Vector3d(std::cos(phi), std::sin(phi), 0);
      T = Eigen::Vector3d(-std::sin(phi), std::cos(phi), 0);
    } else {
      const double s = static_cast<double>(i) / (S - 1);
      P = (1 - s) * (1 - s) * sw.a + 2 * s * (1 - s) * sw.c + s * s * sw.b;
      T = 2 * (1 - s) * (sw.c - sw.a) + 2 * s * (sw.b - sw.c);
    }
    centers.push_back(P.cwiseProduct(D));
    tangents.push_back(T.cwiseProduct(D).normalized());
  }
  auto hit = [&](const Eigen::Vector3d& o, const Eigen::Vector3d& d) {
    const auto h = shape.firstHit(o, d);
    CARPUS_ASSERT(h.has_value(), shape.name(), ": generator ray from (", o.transpose(), ") misses");
    return *h;
  };
  for (int i = 0; i < S; ++i) {
    const Eigen::Vector3d t = tangents[i];
    const Eigen::Vector3d u = (sw.reference - sw.reference.dot(t) * t).normalized();
    const Eigen::Vector3d v = t.cross(u);
    Eigen::Vector3d c = centers[i];
    // Centre the station in its cross-section (midpoint of the extents along u, then v).
    for (const Eigen::Vector3d& dir : {u, v}) {
      const Eigen::Vector3d p = hit(c, dir), m = hit(c, -dir);
      c = 0.5 * (p + m);
    }
    centers[i] = c;
    for (int k = 0; k < K; ++k) {
      const double ang = sw.ringPhase + 2 * kPi * k / K;
      pts.push_back(hit(c, std::cos(ang) * u + std::sin(ang) * v));
    }
  }
  PolygonMesh m;
  auto id = [&](int i, int k) { return ((i % S) * K) + (k % K); };
  const int nTube = sw.closedRing ? S : S - 1;
  for (int i = 0; i < nTube; ++i)
    for (int k = 0; k < K; ++k) m.faces.push_back({id(i, k), id(i, k + 1), id(i + 1, k + 1), id(i + 1, k)});
  if (!sw.closedRing) {
    // Caps: a tip vertex on the axis, 4 quads around it (8-vertex rings).
    auto cap = [&](int station, double dirSign) {
      const int tip = static_cast<int>(pts.size());
      pts.push_back(hit(centers[station], dirSign * tangents[station]));
      for (int k = 0; k < K; k += 2) {
        if (dirSign > 0)
          m.faces.push_back({id(station, k), id(station, k + 1), id(station, k + 2), tip});
        else
          m.faces.push_back({id(station, k + 2), id(station, k + 1), id(station, k), tip});
      }
    };
    if (!sw.openStart) cap(0, -1.0);
    cap(S - 1, 1.0);
  }
  m.vertices.resize(static_cast<Eigen::Index>(pts.size()), 3);
  for (std::size_t i = 0; i < pts.size(); ++i) m.vertices.row(static_cast<Eigen::Index>(i)) = pts[i];
  return m;
}

}  // namespace carpus::fit
