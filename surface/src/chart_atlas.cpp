#include "carpus/surface/chart_atlas.h"

#include <algorithm>
#include <cmath>

#include "carpus/surface/error.h"

namespace carpus {
namespace {

constexpr double kPi = 3.14159265358979323846;

double binomial(int n, int k) {
  double r = 1;
  for (int i = 1; i <= k; ++i) r = r * (n - k + i) / i;
  return r;
}

// Quad corner k: z = alpha * (s + i t) + beta puts corner k at 0 with the edge to corner k+1 on the
// positive real axis and the edge to corner k-1 on the positive imaginary axis.
const Complex kAlpha[4] = {{1, 0}, {0, -1}, {-1, 0}, {0, 1}};
const Complex kBeta[4] = {{0, 0}, {0, 1}, {1, 1}, {1, 0}};

}  // namespace

BlendFunction::BlendFunction(int k, double r0, double r1) : k_(k), r0_(r0), r1_(r1), invWidth_(1.0 / (r1 - r0)) {
  if (k < 1) CARPUS_THROW_INPUT("blend continuity k must be >= 1 (or infinity), got ", k);
  if (k != kSmoothInfinity && k > 20) CARPUS_THROW_INPUT("blend continuity k must be <= 20 or infinity, got ", k);
  if (!(r0 > 0 && r0 < r1 && r1 <= 1))
    CARPUS_THROW_INPUT("blend radii need 0 < r0 < r1 <= 1, got r0 = ", r0, ", r1 = ", r1);
  if (k != kSmoothInfinity) {
    // h_k(x) = x^(k+1) sum_j C(k+j, j) (1-x)^j; store C(k+j, j).
    c_ = (2 * k + 1) * binomial(2 * k, k);
    smoothstep_.resize(k + 1);
    for (int j = 0; j <= k; ++j) smoothstep_[j] = binomial(k + j, j);
    if (k <= 6) {
      // h_k(x) = x^(k+1) sum_j C(k+j, j) (1 - x)^j expanded: (1-x)^j = sum_i C(j, i) (-x)^i.
      horner_.assign(2 * k + 2, 0.0);
      for (int j = 0; j <= k; ++j)
        for (int i = 0; i <= j; ++i)
          horner_[k + 1 + i] += smoothstep_[j] * binomial(j, i) * ((i % 2) ? -1.0 : 1.0);
    }
  }
}

double BlendFunction::slowValue(double x) const {
  if (k_ != kSmoothInfinity) {
    // h(u) = u^(k+1) sum_j C(k+j, j) (1-u)^j at the nearer end (b = 1 - h(x) = h(1 - x)).
    const double u = x < 0.5 ? x : 1.0 - x;
    double sum = 0, vj = 1, uk1 = u;
    for (int j = 0; j <= k_; ++j) {
      sum += smoothstep_[j] * vj;
      vj *= 1.0 - u;
    }
    for (int i = 0; i < k_; ++i) uk1 *= u;
    return x < 0.5 ? 1.0 - uk1 * sum : uk1 * sum;
  }
  const double g = 2.0 * (1.0 / std::sqrt(1.0 - x) - 1.0 / std::sqrt(x));
  if (g > 700) return 0.0;
  if (g < -700) return 1.0;
  return 1.0 / (1.0 + std::exp(g));
}

double BlendFunction::evaluateSmooth(double r, double* d1, double* d2) const {
  const double width = r1_ - r0_;
  const double x = (r - r0_) / width;
  // C^inf: b = 1 / (1 + exp(g)), g = 2 (1/sqrt(1-x) - 1/sqrt(x)).
  const double g = 2.0 * (1.0 / std::sqrt(1.0 - x) - 1.0 / std::sqrt(x));
  if (g > 700) return 0.0;
  if (g < -700) return 1.0;
  const double b = 1.0 / (1.0 + std::exp(g));
  if (d1 || d2) {
    const double sp = b * (1.0 - b);  // -db/dg
    const double g1 = std::pow(1.0 - x, -1.5) + std::pow(x, -1.5);
    if (d1) *d1 = -sp * g1 / width;
    if (d2) {
      const double g2 = 1.5 * std::pow(1.0 - x, -2.5) - 1.5 * std::pow(x, -2.5);
      // d2b/dg2 = sp (1 - 2b)
      *d2 = (sp * (1.0 - 2.0 * b) * g1 * g1 - sp * g2) / (width * width);
    }
  }
  return b;
}

Complex CornerMap::chartCoordinatePower(Complex z) const {
  const double r2 = abs2(z);
  if (r2 == 0.0) return Complex(0, 0);
  const double theta = std::atan2(z.imag(), z.real());
  const double mag = std::exp(0.5 * exponent * std::log(r2));
  return rotation * Complex(mag * std::cos(exponent * theta), mag * std::sin(exponent * theta));
}

ChartAtlas::ChartAtlas(const PolyhedronTopology& T, const BlendFunction& blend) : blend_(blend) {
  if (!T.isAllQuads()) CARPUS_THROW_INPUT("the chart atlas needs an all-quad manifold polyhedron");
  charts_.resize(T.nVertices());
  corners_.resize(4 * static_cast<std::size_t>(T.nFaces()));
  for (int v = 0; v < T.nVertices(); ++v) {
    ChartInfo& info = charts_[v];
    const std::vector<int> out = T.outgoingHalfedges(v);
    info.valence = static_cast<int>(out.size());
    info.boundary = T.isBoundaryVertex(v);
    const double n = info.valence;
    const double exponent = info.boundary ? 2.0 / n : 4.0 / n;
    const double sectorAngle = info.boundary ? kPi / n : 2.0 * kPi / n;
    for (int j = 0; j < info.valence; ++j) {
      const int h = out[j];
      const int q = T.face(h);
      const int k = h - T.faceHalfedge(q);
      info.quads.push_back(q);
      info.corners.push_back(k);
      CornerMap& c = corners_[4 * q + k];
      c.vertex = v;
      c.sector = j;
      c.exponent = exponent;
      c.rotation = (j == 0) ? Complex(1, 0) : std::polar(1.0, sectorAngle * j);
      c.alpha = kAlpha[k];
      c.beta = kBeta[k];
      c.supportRadiusZ = std::pow(blend.r1(), 1.0 / exponent);
    }
  }
}

Complex ChartAtlas::toChart(const SurfacePoint& p, int k) const {
  const CornerMap& c = corner(p.quad, k);
  return c.chartCoordinate(c.cornerCoordinate(p.s, p.t));
}

SurfacePoint ChartAtlas::fromChart(int v, Complex w) const {
  const ChartInfo& info = charts_[v];
  const int n = info.valence;
  if ((!info.boundary && n == 4) || (info.boundary && n == 2)) {
    // Exponent 1: the sectors are the quadrants and the inverse map is a quarter-turn rotation (no
    // trigonometry). Same sector rule as below: arg in [j pi/2, (j + 1) pi/2).
    double re = w.real(), im = w.imag();
    if (info.boundary && im < 0) {  // below the boundary: onto it, keeping |w|
      re = re < 0 ? -absFast(w) : absFast(w);
      im = 0;
    }
    // The four sector tests exclude each other (none holds at w = 0 or NaN: j = 0). Without branches:
    // Newton iterates land in random sectors.
    const int in1 = re <= 0 && im > 0, in2 = re < 0 && im <= 0, in3 = re >= 0 && im < 0;
    const int j = std::min(in1 + 2 * in2 + 3 * in3, n - 1);
    const double zr[4] = {re, im, -re, -im}, zi[4] = {im, -re, -im, re};  // w * exp(-i j pi / 2)
    Complex z(zr[j], zi[j]);
    z = Complex(std::max(z.real(), 0.0), std::max(z.imag(), 0.0));
    const int q = info.quads[j];
    const CornerMap& c = corner(q, info.corners[j]);
    const Complex st = c.quadCoordinate(z);
    return SurfacePoint{q, std::clamp(st.real(), 0.0, 1.0), std::clamp(st.imag(), 0.0, 1.0)};
  }
  double arg = std::atan2(w.imag(), w.real());
  const double r = absFast(w);
  int j;
  if (info.boundary) {
    if (arg < 0) arg = (arg < -0.5 * kPi) ? kPi : 0.0;  // below the boundary: clamp onto it
    j = std::min(n - 1, static_cast<int>(arg * n / kPi));
  } else {
    if (arg < 0) arg += 2.0 * kPi;
    j = std::min(n - 1, static_cast<int>(arg * n / (2.0 * kPi)));
  }
  const int q = info.quads[j];
  const CornerMap& c = corner(q, info.corners[j]);
  const double sectorAngle = info.boundary ? kPi / n : 2.0 * kPi / n;
  const double local = std::clamp(arg - sectorAngle * j, 0.0, sectorAngle);
  const Complex z = (r == 0) ? Complex(0, 0)
                             : std::polar(std::pow(r, 1.0 / c.exponent), local / c.exponent);
  const Complex st = c.quadCoordinate(z);
  return SurfacePoint{q, std::clamp(st.real(), 0.0, 1.0), std::clamp(st.imag(), 0.0, 1.0)};
}

bool ChartAtlas::transition(int v, Complex w, int u, Complex* wu) const {
  const SurfacePoint p = fromChart(v, w);
  for (int k = 0; k < 4; ++k) {
    if (corner(p.quad, k).vertex != u) continue;
    *wu = toChart(p, k);
    return absFast(*wu) < 1.0;
  }
  return false;
}

void ChartAtlas::partitionOfUnity(const SurfacePoint& p, double weights[4]) const {
  double sum = 0;
  for (int k = 0; k < 4; ++k) {
    const CornerMap& c = corner(p.quad, k);
    const Complex z = c.cornerCoordinate(p.s, p.t);
    weights[k] = abs2(z) < c.supportRadiusZ * c.supportRadiusZ
                     ? blend_.evaluate(absFast((c.chartCoordinate(z))))
                     : 0.0;
    sum += weights[k];
  }
  for (int k = 0; k < 4; ++k) weights[k] /= sum;
}

}  // namespace carpus
