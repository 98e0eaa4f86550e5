// Truncated bivariate Taylor arithmetic ("jets") for derivatives of arbitrary order of smooth
// functions of two variables (continuity tests of C^k surfaces).
//
// A Jet of order N at (x0, y0) holds the plain Taylor coefficients a_ij, i + j <= N, of
//     f(x0 + dx, y0 + dy) = sum_{i+j<=N} a_ij dx^i dy^j + O(|d|^(N+1)),
// so that d^(i+j) f / dx^i dy^j (x0, y0) = a_ij * i! * j!  (derivative(i, j)).
// N is a runtime order in [0, kMaxOrder]; storage is a fixed-capacity array, the arithmetic never
// allocates. Binary operations require equal orders (a mismatch is a bug and throws InternalError;
// use truncated() to lower an order explicitly). Elementary functions use the univariate Taylor
// composition f(a) = sum_k f^(k)(a0) / k! (a - a0)^k, evaluated by Horner's rule.
// Domains follow the scalar functions: log/sqrt/pow with a non-integer exponent need a0 > 0 for
// finite derivatives (a0 = 0 gives inf/NaN derivatives, a0 < 0 gives NaN).
// ComplexJet is a complex-valued function of (x, y) as a pair of real jets (re, im), with
// +, -, *, complex constants, exp and the principal power z^e for real e.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <complex>
#include <cstddef>
#include <limits>

#include "carpus/surface/error.h"

namespace carpus::detail {

class Jet {
 public:
  static constexpr int kMaxOrder = 10;
  static constexpr int kCapacity = (kMaxOrder + 1) * (kMaxOrder + 2) / 2;  // 66

  /// Storage index of a_ij: coefficients are ordered by total degree, then by j.
  static constexpr int index(int i, int j) { return (i + j) * (i + j + 1) / 2 + j; }
  /// Number of coefficients of a jet of the given order: (N + 1)(N + 2) / 2.
  static constexpr int size(int order) { return (order + 1) * (order + 2) / 2; }

  /// The constant 0 of order 0.
  Jet() = default;

  static Jet constant(double value, int order) {
    Jet r(order);
    r.c_[0] = value;
    return r;
  }
  /// The coordinate x expanded at x0: x0 + dx.
  static Jet variableX(double x0, int order) {
    Jet r = constant(x0, order);
    if (order >= 1) r.c_[index(1, 0)] = 1.0;
    return r;
  }
  /// The coordinate y expanded at y0: y0 + dy.
  static Jet variableY(double y0, int order) {
    Jet r = constant(y0, order);
    if (order >= 1) r.c_[index(0, 1)] = 1.0;
    return r;
  }

  int order() const { return order_; }
  int size() const { return size(order_); }
  double value() const { return c_[0]; }
  /// Taylor coefficient a_ij, i, j >= 0, i + j <= order().
  double coeff(int i, int j) const {
    checkIndex(i, j);
    return c_[static_cast<std::size_t>(index(i, j))];
  }
  double& coeff(int i, int j) {
    checkIndex(i, j);
    return c_[static_cast<std::size_t>(index(i, j))];
  }
  /// d^(i+j) f / dx^i dy^j at the expansion point: a_ij * i! * j!.
  double derivative(int i, int j) const {
    const double a = coeff(i, j);  // checks (i, j) before the factorial table is indexed
    return a * factorial(i) * factorial(j);
  }
  /// Coefficients in storage order (size() entries, see index()).
  const double* data() const { return c_.data(); }
  double* data() { return c_.data(); }

  /// The same expansion truncated to a lower (or equal) order.
  Jet truncated(int order) const {
    CARPUS_ASSERT(order >= 0 && order <= order_, "order ", order, " not in [0, ", order_, "]");
    Jet r(order);
    std::copy_n(c_.begin(), size(order), r.c_.begin());
    return r;
  }

  /// k! for 0 <= k <= kMaxOrder (exact in double).
  static double factorial(int k) {
    static constexpr std::array<double, kMaxOrder + 1> f = {
        1.0, 1.0, 2.0, 6.0, 24.0, 120.0, 720.0, 5040.0, 40320.0, 362880.0, 3628800.0};
    return f[static_cast<std::size_t>(k)];
  }

  Jet operator-() const {
    Jet r(order_);
    for (int k = 0; k < size(); ++k) r.at(k) = -at(k);
    return r;
  }

  Jet& operator+=(const Jet& b) {
    checkSameOrder(b);
    for (int k = 0; k < size(); ++k) at(k) += b.at(k);
    return *this;
  }
  Jet& operator-=(const Jet& b) {
    checkSameOrder(b);
    for (int k = 0; k < size(); ++k) at(k) -= b.at(k);
    return *this;
  }
  Jet& operator*=(const Jet& b) { return *this = *this * b; }
  Jet& operator/=(const Jet& b) { return *this = *this / b; }

  Jet& operator+=(double s) {
    c_[0] += s;
    return *this;
  }
  Jet& operator-=(double s) {
    c_[0] -= s;
    return *this;
  }
  Jet& operator*=(double s) {
    for (int k = 0; k < size(); ++k) at(k) *= s;
    return *this;
  }
  Jet& operator/=(double s) {
    for (int k = 0; k < size(); ++k) at(k) /= s;
    return *this;
  }

  friend Jet operator+(Jet a, const Jet& b) { return a += b; }
  friend Jet operator-(Jet a, const Jet& b) { return a -= b; }
  friend Jet operator+(Jet a, double s) { return a += s; }
  friend Jet operator+(double s, Jet a) { return a += s; }
  friend Jet operator-(Jet a, double s) { return a -= s; }
  friend Jet operator-(double s, const Jet& a) { return (-a) += s; }
  friend Jet operator*(Jet a, double s) { return a *= s; }
  friend Jet operator*(double s, Jet a) { return a *= s; }
  friend Jet operator/(Jet a, double s) { return a /= s; }

  /// Cauchy product, O(N^4).
  friend Jet operator*(const Jet& a, const Jet& b) {
    a.checkSameOrder(b);
    Jet r(a.order_);
    for (int d = 0; d <= a.order_; ++d) {
      for (int j = 0; j <= d; ++j) {
        const int i = d - j;
        double s = 0.0;
        for (int p = 0; p <= i; ++p)
          for (int q = 0; q <= j; ++q) s += a.at(index(p, q)) * b.at(index(i - p, j - q));
        r.at(index(i, j)) = s;
      }
    }
    return r;
  }

  /// Quotient by back substitution in c * b = a, degree by degree, O(N^4).
  friend Jet operator/(const Jet& a, const Jet& b) {
    a.checkSameOrder(b);
    return divide(a.c_.data(), b);
  }
  friend Jet operator/(double s, const Jet& b) {
    std::array<double, kCapacity> a{};
    a[0] = s;
    return divide(a.data(), b);
  }

  /// sum_k t[k] (a - a0)^k for k = 0..order(): the composition with a univariate function whose
  /// Taylor coefficients at a0 = a.value() are t[k] = f^(k)(a0) / k!. t needs order() + 1 entries.
  friend Jet composeTaylor(const Jet& a, const double* t);

 private:
  explicit Jet(int order) : order_(order) {
    CARPUS_ASSERT(order >= 0 && order <= kMaxOrder, "jet order ", order, " not in [0, ",
                  kMaxOrder, "]");
  }

  double at(int k) const { return c_[static_cast<std::size_t>(k)]; }
  double& at(int k) { return c_[static_cast<std::size_t>(k)]; }

  void checkIndex(int i, int j) const {
    CARPUS_ASSERT(i >= 0 && j >= 0 && i + j <= order_, "coefficient (", i, ", ", j,
                  ") outside a jet of order ", order_);
  }
  void checkSameOrder(const Jet& b) const {
    CARPUS_ASSERT(order_ == b.order_, "jet orders differ: ", order_, " and ", b.order_);
  }

  // r * h for h with zero constant term (skips the q = p = 0 terms of h).
  static Jet mulNoConstant(const Jet& r, const Jet& h) {
    Jet out(r.order_);
    for (int d = 1; d <= r.order_; ++d) {
      for (int j = 0; j <= d; ++j) {
        const int i = d - j;
        double s = 0.0;
        for (int p = 0; p <= i; ++p)
          for (int q = 0; q <= j; ++q)
            if (p + q > 0) s += h.at(index(p, q)) * r.at(index(i - p, j - q));
        out.at(index(i, j)) = s;
      }
    }
    return out;
  }

  static Jet divide(const double* a, const Jet& b) {
    Jet r(b.order_);
    const double inv = 1.0 / b.c_[0];
    for (int d = 0; d <= b.order_; ++d) {
      for (int j = 0; j <= d; ++j) {
        const int i = d - j;
        double s = a[index(i, j)];
        for (int p = 0; p <= i; ++p)
          for (int q = 0; q <= j; ++q)
            if (p + q > 0) s -= b.at(index(p, q)) * r.at(index(i - p, j - q));
        r.at(index(i, j)) = s * inv;
      }
    }
    return r;
  }

  int order_ = 0;
  std::array<double, kCapacity> c_{};
};

inline Jet composeTaylor(const Jet& a, const double* t) {
  // Horner's rule in h = a - a0 (zero constant term).
  const int n = a.order_;
  Jet h = a;
  h.c_[0] = 0.0;
  Jet r = Jet::constant(t[n], n);
  for (int k = n - 1; k >= 0; --k) {
    r = Jet::mulNoConstant(r, h);
    r.c_[0] += t[k];
  }
  return r;
}

/// f(a) for a univariate f given its derivatives derivs[k] = f^(k)(a0), k = 0..a.order().
inline Jet compose(const Jet& a, const double* derivs) {
  std::array<double, Jet::kMaxOrder + 1> t{};
  for (int k = 0; k <= a.order(); ++k)
    t[static_cast<std::size_t>(k)] = derivs[k] / Jet::factorial(k);
  return composeTaylor(a, t.data());
}

using JetTaylor = std::array<double, Jet::kMaxOrder + 1>;

inline Jet exp(const Jet& a) {
  JetTaylor t{};
  t[0] = std::exp(a.value());
  for (int k = 1; k <= a.order(); ++k)
    t[static_cast<std::size_t>(k)] = t[static_cast<std::size_t>(k - 1)] / k;
  return composeTaylor(a, t.data());
}

/// Natural logarithm; finite derivatives need a0 > 0.
inline Jet log(const Jet& a) {
  JetTaylor t{};
  const double a0 = a.value();
  t[0] = std::log(a0);
  const double q = -1.0 / a0;
  double p = -1.0;  // (-1/a0)^k * (-1) = (-1)^(k-1) / a0^k
  for (int k = 1; k <= a.order(); ++k) {
    p *= q;
    t[static_cast<std::size_t>(k)] = p / k;
  }
  return composeTaylor(a, t.data());
}

/// a^e for real e. For non-integer e this needs a0 > 0; a non-negative integer e is exact for
/// any a0 (the series terminates), a negative integer e needs a0 != 0.
inline Jet pow(const Jet& a, double e) {
  JetTaylor t{};
  const double a0 = a.value();
  t[0] = std::pow(a0, e);
  double binom = 1.0;  // binomial(e, k)
  for (int k = 1; k <= a.order(); ++k) {
    binom *= (e - (k - 1)) / k;
    if (binom == 0.0) break;  // e is an integer in [0, k): the remaining terms vanish
    t[static_cast<std::size_t>(k)] = binom * std::pow(a0, e - k);
  }
  return composeTaylor(a, t.data());
}

/// Square root; finite derivatives need a0 > 0.
inline Jet sqrt(const Jet& a) {
  JetTaylor t{};
  const double a0 = a.value();
  t[0] = std::sqrt(a0);
  double binom = 1.0;  // binomial(1/2, k)
  double v = t[0];     // a0^(1/2 - k)
  for (int k = 1; k <= a.order(); ++k) {
    binom *= (0.5 - (k - 1)) / k;
    v /= a0;
    t[static_cast<std::size_t>(k)] = binom * v;
  }
  return composeTaylor(a, t.data());
}

inline Jet sin(const Jet& a) {
  JetTaylor t{};
  const double s = std::sin(a.value()), c = std::cos(a.value());
  const double cyc[4] = {s, c, -s, -c};
  for (int k = 0; k <= a.order(); ++k)
    t[static_cast<std::size_t>(k)] = cyc[k % 4] / Jet::factorial(k);
  return composeTaylor(a, t.data());
}

inline Jet cos(const Jet& a) {
  JetTaylor t{};
  const double s = std::sin(a.value()), c = std::cos(a.value());
  const double cyc[4] = {c, -s, -c, s};
  for (int k = 0; k <= a.order(); ++k)
    t[static_cast<std::size_t>(k)] = cyc[k % 4] / Jet::factorial(k);
  return composeTaylor(a, t.data());
}

/// Arctangent around any a0: atan^(k)(a0) / k! = Im(q^k) / k with q = -1 / (a0 + i).
inline Jet atan(const Jet& a) {
  JetTaylor t{};
  const double a0 = a.value();
  t[0] = std::atan(a0);
  const double den = 1.0 + a0 * a0;
  // q = -1/(a0 + i) = (-a0 + i) / (1 + a0^2); for |a0| > 1e154 den overflows, use the other form.
  const std::complex<double> q = std::isfinite(den) ? std::complex<double>(-a0 / den, 1.0 / den)
                                                    : -1.0 / std::complex<double>(a0, 1.0);
  std::complex<double> p = 1.0;
  for (int k = 1; k <= a.order(); ++k) {
    p *= q;
    t[static_cast<std::size_t>(k)] = p.imag() / k;
  }
  return composeTaylor(a, t.data());
}

/// atan2(y, x) with the value std::atan2(y0, x0) in [-pi, pi]; valid for every (x0, y0) != 0.
/// With z = x + i y, arg z = arg z0 + arg(z / z0), and z / z0 = u + i v has u0 = 1, v0 = 0, so
/// arg(z / z0) = atan(v / u) expands around 0 without any division by a small number.
/// (x0, y0) = (0, 0) gives NaN derivatives.
inline Jet atan2(const Jet& y, const Jet& x) {
  const double x0 = x.value(), y0 = y.value();
  const double s = std::max(std::abs(x0), std::abs(y0));
  const int n = x.order();
  CARPUS_ASSERT(y.order() == n, "jet orders differ: ", y.order(), " and ", n);
  if (!(s > 0.0) || !std::isfinite(s)) {
    Jet r = Jet::constant(std::numeric_limits<double>::quiet_NaN(), n);
    std::fill_n(r.data(), r.size(), std::numeric_limits<double>::quiet_NaN());
    r.data()[0] = std::atan2(y0, x0);
    return r;
  }
  const double xs = x0 / s, ys = y0 / s;
  const double scale = 1.0 / (s * (xs * xs + ys * ys));  // conj(z0) / |z0|^2 = (xs - i ys) * scale
  Jet u = (xs * scale) * x + (ys * scale) * y;  // Re(z / z0)
  Jet v = (xs * scale) * y - (ys * scale) * x;  // Im(z / z0)
  u.data()[0] = 1.0;
  v.data()[0] = 0.0;
  const Jet w = v / u;
  JetTaylor t{};  // atan around 0: w - w^3/3 + w^5/5 - ...
  for (int k = 1; k <= n; k += 2)
    t[static_cast<std::size_t>(k)] = ((k / 2) % 2 == 0 ? 1.0 : -1.0) / k;
  Jet r = composeTaylor(w, t.data());
  r.data()[0] = std::atan2(y0, x0);
  return r;
}

/// A complex-valued function of (x, y) as a pair of real jets: re + i im.
struct ComplexJet {
  Jet re, im;

  static ComplexJet constant(std::complex<double> value, int order) {
    return {Jet::constant(value.real(), order), Jet::constant(value.imag(), order)};
  }
  /// z = x + i y expanded at z0 = x0 + i y0.
  static ComplexJet variableZ(std::complex<double> z0, int order) {
    return {Jet::variableX(z0.real(), order), Jet::variableY(z0.imag(), order)};
  }

  int order() const { return re.order(); }
  std::complex<double> value() const { return {re.value(), im.value()}; }
  std::complex<double> coeff(int i, int j) const { return {re.coeff(i, j), im.coeff(i, j)}; }
  std::complex<double> derivative(int i, int j) const {
    return {re.derivative(i, j), im.derivative(i, j)};
  }

  ComplexJet operator-() const { return {-re, -im}; }
  friend ComplexJet operator+(const ComplexJet& a, const ComplexJet& b) {
    return {a.re + b.re, a.im + b.im};
  }
  friend ComplexJet operator-(const ComplexJet& a, const ComplexJet& b) {
    return {a.re - b.re, a.im - b.im};
  }
  friend ComplexJet operator*(const ComplexJet& a, const ComplexJet& b) {
    return {a.re * b.re - a.im * b.im, a.re * b.im + a.im * b.re};
  }
  friend ComplexJet operator*(const ComplexJet& a, std::complex<double> s) {
    return {s.real() * a.re - s.imag() * a.im, s.real() * a.im + s.imag() * a.re};
  }
  friend ComplexJet operator*(std::complex<double> s, const ComplexJet& a) { return a * s; }
  friend ComplexJet operator*(const ComplexJet& a, double s) { return {a.re * s, a.im * s}; }
  friend ComplexJet operator*(double s, const ComplexJet& a) { return a * s; }
  friend ComplexJet operator*(const ComplexJet& a, const Jet& s) { return {a.re * s, a.im * s}; }
  friend ComplexJet operator*(const Jet& s, const ComplexJet& a) { return a * s; }
  friend ComplexJet operator+(const ComplexJet& a, std::complex<double> s) {
    return {a.re + s.real(), a.im + s.imag()};
  }
  friend ComplexJet operator+(std::complex<double> s, const ComplexJet& a) { return a + s; }
  friend ComplexJet operator-(const ComplexJet& a, std::complex<double> s) {
    return {a.re - s.real(), a.im - s.imag()};
  }
  friend ComplexJet operator-(std::complex<double> s, const ComplexJet& a) { return (-a) + s; }
};

/// e^a = e^re (cos im + i sin im).
inline ComplexJet exp(const ComplexJet& a) {
  const Jet m = exp(a.re);
  return {m * cos(a.im), m * sin(a.im)};
}

/// sum_k t[k] (a - a0)^k, k = 0..order(), for a holomorphic univariate f with Taylor
/// coefficients t[k] = f^(k)(a0) / k! at a0 = a.value() (Horner's rule in complex jets).
inline ComplexJet composeTaylor(const ComplexJet& a, const std::complex<double>* t) {
  const int n = a.order();
  ComplexJet h = a;
  h.re.data()[0] = 0.0;
  h.im.data()[0] = 0.0;
  ComplexJet r = ComplexJet::constant(t[n], n);
  for (int k = n - 1; k >= 0; --k) {
    r = r * h;
    r.re.data()[0] += t[k].real();
    r.im.data()[0] += t[k].imag();
  }
  return r;
}

/// Principal power z^e for real e, z0 != 0. The value is the polar form
/// |z0|^e (cos(e arg z0) + i sin(e arg z0)) with arg z0 = atan2(im, re) in [-pi, pi] (the
/// std::pow convention, including the side of the cut given by the sign of a zero imaginary part);
/// the higher coefficients come from the complex binomial series
///   z^e = z0^e (1 + (z - z0) / z0)^e = sum_k binomial(e, k) z0^(e-k) (z - z0)^k,
/// which is the same local expansion but avoids the cancellation between the separately expanded
/// |z|^e and e^(i e arg z) factors.
inline ComplexJet pow(const ComplexJet& z, double e) {
  const std::complex<double> z0 = z.value();
  std::array<std::complex<double>, Jet::kMaxOrder + 1> t{};
  t[0] = std::polar(std::pow(std::abs(z0), e), e * std::atan2(z0.imag(), z0.real()));
  const std::complex<double> q = 1.0 / z0;
  std::complex<double> p = t[0];  // z0^(e-k)
  double binom = 1.0;             // binomial(e, k)
  for (int k = 1; k <= z.order(); ++k) {
    binom *= (e - (k - 1)) / k;
    if (binom == 0.0) break;  // e is an integer in [0, k): the remaining terms vanish
    p *= q;
    t[static_cast<std::size_t>(k)] = binom * p;
  }
  return composeTaylor(z, t.data());
}

}  // namespace carpus::detail
