// ChartAtlas: one chart per vertex of the all-quad manifold polyhedron, its analytic chart maps and
// transition maps, and the C^k blend functions whose normalised sum is the partition of unity.
// No coordinates in R^3 here: the atlas is pure topology (design.md 2.2-2.3, docs/surface.md).
//
// Quad j around a vertex v of valence n (counter-clockwise) has the corner coordinate z_j, a complex
// number with v at 0 and the quad's two edges at v along the positive real and imaginary axes. The
// chart map is w = exp(i*theta_j) * z_j^e with e = 4/n, theta_j = 2*pi*j/n for interior vertices and
// e = 2/m, theta_j = pi*j/m for a boundary vertex with m quads (the quads fill the upper half disk).
// The chart's blend function is b(|w|): 1 for |w| <= r0, 0 for |w| >= r1, C^k (or C^inf) between.
#pragma once

#include <cmath>
#include <complex>
#include <limits>
#include <vector>

#include "carpus/surface/polyhedron.h"
#include "carpus/surface/surface_point.h"

namespace carpus {

using Complex = std::complex<double>;

/// |z|^2 and |z| without libstdc++'s hypot-based std::norm / std::abs (hot paths).
inline double abs2(Complex z) { return z.real() * z.real() + z.imag() * z.imag(); }
inline double absFast(Complex z) { return std::sqrt(abs2(z)); }

/// Continuity order for C^infinity blends.
constexpr int kSmoothInfinity = std::numeric_limits<int>::max();

/// The radial blend b(r) of one chart, with derivatives.
class BlendFunction {
 public:
  /// k >= 1 (or kSmoothInfinity); 0 < r0 < r1 <= 1.
  BlendFunction(int k, double r0, double r1);
  int k() const { return k_; }
  double r0() const { return r0_; }
  double r1() const { return r1_; }
  /// The constants evaluate() uses for a finite k: c = (2k + 1) C(2k, k) and 1 / (r1 - r0).
  double derivativeConstant() const { return c_; }
  double inverseWidth() const { return invWidth_; }
  /// b(r), and b'(r), b''(r) when the pointers are non-null.
  double evaluate(double r, double* d1 = nullptr, double* d2 = nullptr) const {
    // Inline (the evaluation calls it per chart); the C^inf blend out of line.
    if (d1) *d1 = 0;
    if (d2) *d2 = 0;
    if (r <= r0_) return 1.0;
    if (r >= r1_) return 0.0;
    if (!d1 && !d2) return value(r);
    if (k_ == kSmoothInfinity) return evaluateSmooth(r, d1, d2);
    // b = 1 - h(x); h'(x) = c x^k (1-x)^k with c = (2k+1) C(2k, k); h''(x) = c k x^(k-1) (1-x)^(k-1) (1 - 2x).
    // c and 1 / width kept by the constructor: no division beyond x.
    const double x = (r - r0_) / (r1_ - r0_);
    const double y = 1.0 - x;
    double xk1 = 1, yk1 = 1;  // x^(k-1), (1-x)^(k-1)
    for (int i = 1; i < k_; ++i) {
      xk1 *= x;
      yk1 *= y;
    }
    const double c = c_;
    const double iw = invWidth_;
    if (d1) *d1 = -c * (xk1 * x) * (yk1 * y) * iw;
    if (d2) *d2 = -c * k_ * (xk1 * yk1) * (1.0 - 2.0 * x) * (iw * iw);
    return valueAt(x);  // value(r) with the x above
  }
  /// b(r) only.
  double value(double r) const {
    if (r <= r0_) return 1.0;
    if (r >= r1_) return 0.0;
    return valueAt((r - r0_) / (r1_ - r0_));
  }

 private:
  int k_;
  double r0_, r1_;
  double invWidth_;  ///< 1 / (r1 - r0)
  double c_ = 0;     ///< (2k + 1) C(2k, k): h'(x) = c x^k (1 - x)^k (finite k)
  std::vector<double> smoothstep_;  ///< C(k + j, j), j = 0..k (finite k)
  std::vector<double> horner_;      ///< monomial coefficients of h_k(x) for k <= 6
  double slowValue(double x) const;
  double evaluateSmooth(double r, double* d1, double* d2) const;  ///< evaluate() of the C^inf blend, r0 < r < r1
  /// b at x = (r - r0) / (r1 - r0) in (0, 1), for value() and evaluate().
  double valueAt(double x) const {
    // h_k in monomial form, evaluated at the nearer end: b = 1 - h(x) = h(1 - x) (symmetry), so the
    // value is accurate relative to its size near both ends.
    const double y = x < 0.5 ? x : 1.0 - x;
    if (k_ == 2) {
      // The default C^2 blend, h(x) = x^3 (10 - 15 x + 6 x^2): the Horner loop below written out, the
      // same operations in the same order (the loop adds three zero coefficients, which changes
      // nothing), without the loop's dependent chain through memory.
      const double v = (((6.0 * y - 15.0) * y + 10.0) * y) * y * y;
      return x < 0.5 ? 1.0 - v : v;
    }
    if (!horner_.empty()) {
      double v = horner_.back();
      for (std::size_t i = horner_.size() - 1; i-- > 0;) v = v * y + horner_[i];
      return x < 0.5 ? 1.0 - v : v;
    }
    return slowValue(x);
  }
};

/// The chart map of one quad corner: w = rotation * z^exponent, z = alpha * (s + i t) + beta.
struct CornerMap {
  int vertex = -1;          ///< chart (manifold vertex) at this corner
  int sector = -1;          ///< position j of the quad in the vertex's counter-clockwise fan
  double exponent = 1;      ///< 4/n (interior) or 2/m (boundary)
  Complex rotation{1, 0};   ///< exp(i theta_j)
  Complex alpha{1, 0};      ///< dz / d(s + i t): 1, -i, -1 or i for corners 0..3
  Complex beta{0, 0};       ///< z at (s, t) = (0, 0)
  double supportRadiusZ = 1;  ///< |z| below which the blend is non-zero: r1^(1/exponent)

  Complex cornerCoordinate(double s, double t) const {
    return Complex(alpha.real() * s - alpha.imag() * t + beta.real(), alpha.real() * t + alpha.imag() * s + beta.imag());
  }
  /// (s + i t) at corner coordinate z: (z - beta) / alpha, computed as (z - beta) conj(alpha), which
  /// gives the division's bits (alpha is 1, -i, -1 or i) without its latency.
  Complex quadCoordinate(Complex z) const {
    const double a = z.real() - beta.real(), b = z.imag() - beta.imag();
    return Complex(a * alpha.real() + b * alpha.imag(), b * alpha.real() - a * alpha.imag());
  }
  /// w = phi(z) for z in the closed first quadrant.
  Complex chartCoordinate(Complex z) const {
    if (exponent == 1.0)
      return Complex(rotation.real() * z.real() - rotation.imag() * z.imag(),
                     rotation.real() * z.imag() + rotation.imag() * z.real());
    return chartCoordinatePower(z);
  }
  Complex chartCoordinatePower(Complex z) const;
};

/// Fan of one chart: the quads around its vertex in counter-clockwise order.
struct ChartInfo {
  int valence = 0;        ///< number of incident quads
  bool boundary = false;  ///< boundary chart: the domain is the upper half disk
  std::vector<int> quads;    ///< quad of sector j
  std::vector<int> corners;  ///< corner index (0..3) of the vertex in quad j
};

class ChartAtlas {
 public:
  /// Builds the atlas of an all-quad polyhedron. Throws InvalidInput if a face is not a quad.
  ChartAtlas(const PolyhedronTopology& quads, const BlendFunction& blend);

  // --- construction data
  int nCharts() const { return static_cast<int>(charts_.size()); }
  int nQuads() const { return static_cast<int>(corners_.size() / 4); }
  const ChartInfo& chart(int v) const { return charts_[v]; }
  const CornerMap& corner(int quad, int k) const { return corners_[4 * quad + k]; }
  const BlendFunction& blend() const { return blend_; }

  // --- maps
  /// Chart coordinate of surface point p in the chart at corner k of p.quad.
  Complex toChart(const SurfacePoint& p, int k) const;
  /// Surface point of chart coordinate w of chart v (|w| < 1; boundary charts need Im w >= 0, a
  /// point slightly below the real axis is clamped onto the boundary).
  SurfacePoint fromChart(int v, Complex w) const;
  /// Transition map: the coordinate in chart u of the point with coordinate w in chart v.
  /// Returns false when the point is not in the domain of chart u.
  bool transition(int v, Complex w, int u, Complex* wu) const;

  // --- partition of unity
  /// Normalised weights of the four corner charts of p.quad at p (zero where a chart's blend is 0).
  /// They sum to 1 up to rounding.
  void partitionOfUnity(const SurfacePoint& p, double weights[4]) const;

 private:
  std::vector<ChartInfo> charts_;
  std::vector<CornerMap> corners_;
  BlendFunction blend_;
};

}  // namespace carpus
