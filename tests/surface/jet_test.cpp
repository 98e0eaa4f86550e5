// Tests of the truncated bivariate Taylor arithmetic (surface/src/jet.h): every operation against
// closed-form derivatives, against Cauchy-integral references, and against algebraic identities.
// References are evaluated in long double (x86 extended precision) so that the 1e-12 relative
// tolerances measure the jets' error, not the reference's.
#include "jet.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <functional>
#include <sstream>
#include <string>
#include <vector>

#include "carpus/surface/error.h"

namespace {

using carpus::detail::ComplexJet;
using carpus::detail::Jet;
using LD = long double;
using cd = std::complex<double>;
using cl = std::complex<LD>;
using Derivs = std::vector<double>;  // d^(i+j) f / dx^i dy^j in Jet::index order

constexpr double kPi = 3.14159265358979323846;
constexpr LD kPiL = 3.14159265358979323846264338327950288L;

LD factorial(int n) {
  LD f = 1.0L;
  for (int k = n; k > 1; --k) f *= k;
  return f;
}
LD binomial(int n, int k) { return factorial(n) / (factorial(k) * factorial(n - k)); }
/// e (e - 1) ... (e - n + 1).
LD falling(LD e, int n) {
  LD f = 1.0L;
  for (int k = 0; k < n; ++k) f *= e - k;
  return f;
}
LD sign(int k) { return k % 2 ? -1.0L : 1.0L; }  // (-1)^k, k >= 0
cl ipow(int j) {                                  // i^j
  static const cl p[4] = {cl(1, 0), cl(0, 1), cl(-1, 0), cl(0, -1)};
  return p[j % 4];
}
/// z^k for integer k by repeated multiplication (std::pow goes through log/exp).
cl cpow(cl z, int k) {
  cl r = 1.0L;
  for (int a = 0; a < std::abs(k); ++a) r *= z;
  return k < 0 ? 1.0L / r : r;
}
double dbl(LD v) { return static_cast<double>(v); }
cd dbl(cl v) { return {dbl(v.real()), dbl(v.imag())}; }
std::size_t at(int i, int j) { return static_cast<std::size_t>(Jet::index(i, j)); }

/// Builds the wanted derivatives from a closed form d(i, j).
Derivs tabulate(int order, const std::function<LD(int, int)>& d) {
  Derivs out(static_cast<std::size_t>(Jet::size(order)));
  for (int n = 0; n <= order; ++n)
    for (int j = 0; j <= n; ++j) out[at(n - j, j)] = dbl(d(n - j, j));
  return out;
}

/// Compares every derivative of a jet with a reference. The error of d_ij is measured relative to
/// max(|want_ij|, floor * scale_n), scale_n = max_{i+j=n} |want_ij|: the plain relative error,
/// except for entries that are zero or nearly so, where it is relative to floor times the size of
/// the derivatives of the same order.
void expectDerivs(const Jet& got, const Derivs& want, double tol, const std::string& what,
                  double floor = 1e-3) {
  ASSERT_EQ(static_cast<std::size_t>(got.size()), want.size()) << what;
  for (int n = 0; n <= got.order(); ++n) {
    double scale = 0.0;
    for (int j = 0; j <= n; ++j) scale = std::max(scale, std::abs(want[at(n - j, j)]));
    for (int j = 0; j <= n; ++j) {
      const int i = n - j;
      const double w = want[at(i, j)], g = got.derivative(i, j);
      const double den = std::max({std::abs(w), floor * scale, 1e-300});
      EXPECT_LE(std::abs(g - w) / den, tol)
          << what << ": d^" << n << "/dx^" << i << "dy^" << j << " got " << g << " want " << w;
    }
  }
}

/// Compares two jets coefficient by coefficient, normwise:
/// |got_ij - want_ij| <= tol max_kl |want_kl|
/// (for identities, whose exact result often has vanishing coefficients, e.g. exp(log g) = g for a
/// cubic g, and whose round-off is set by the intermediate results).
void expectJetsEqual(const Jet& got, const Jet& want, double tol, const std::string& what) {
  ASSERT_EQ(got.order(), want.order()) << what;
  double scale = 0.0;
  for (int k = 0; k < want.size(); ++k) scale = std::max(scale, std::abs(want.data()[k]));
  for (int n = 0; n <= want.order(); ++n)
    for (int j = 0; j <= n; ++j) {
      const int i = n - j;
      const double w = want.coeff(i, j), g = got.coeff(i, j);
      EXPECT_LE(std::abs(g - w), tol * scale)
          << what << ": a_" << i << "," << j << " got " << g << " want " << w;
    }
}

/// Derivatives of an analytic f(x, y) at (x0, y0) by the Cauchy integral formula on the torus
/// |x - x0| = |y - y0| = r, trapezoidal rule with m x m nodes (exponentially convergent), in long
/// double. f must be analytic (with the principal branches agreeing with the real function) on a
/// polydisk about twice as large as the torus.
template <class F>
Derivs cauchyDerivs(F f, double x0, double y0, LD r, int order, int m = 96) {
  std::vector<cl> w(static_cast<std::size_t>(m));
  for (int k = 0; k < m; ++k) w[static_cast<std::size_t>(k)] = std::polar(1.0L, 2 * kPiL * k / m);
  std::vector<cl> v(static_cast<std::size_t>(m * m));
  for (int a = 0; a < m; ++a)
    for (int b = 0; b < m; ++b)
      v[static_cast<std::size_t>(a * m + b)] = f(cl(x0) + r * w[static_cast<std::size_t>(a)],
                                                 cl(y0) + r * w[static_cast<std::size_t>(b)]);
  return tabulate(order, [&](int i, int j) {
    cl s = 0.0L;
    for (int a = 0; a < m; ++a)
      for (int b = 0; b < m; ++b)
        s += v[static_cast<std::size_t>(a * m + b)] *
             std::conj(w[static_cast<std::size_t>((i * a + j * b) % m)]);
    return s.real() / (m * m) / std::pow(r, i + j) * factorial(i) * factorial(j);
  });
}

/// Derivatives of exp(c x y) at (x0, y0), c complex:
/// d^i_x d^j_y = e^(c x0 y0) c^i sum_m C(j, m) i!/(i-m)! y0^(i-m) (c x0)^(j-m).
cl expCxyDerivative(cl c, LD x0, LD y0, int i, int j) {
  cl s = 0.0L;
  for (int m = 0; m <= std::min(i, j); ++m)
    s += binomial(j, m) * falling(i, m) * std::pow(y0, i - m) * cpow(c * x0, j - m);
  return std::exp(c * x0 * y0) * cpow(c, i) * s;
}

/// Derivatives of (x^2 + y^2)^p at z0 = x0 + i y0 != 0: with f = z^p zbar^p,
/// d_x = d + dbar, d_y = i (d - dbar), so d^i_x d^j_y f = i^j sum C(i,a) C(j,b) (-1)^(j-b)
/// d^(a+b) dbar^(i-a+j-b) f, and d^m dbar^l f = (p)_m (p)_l |z0|^(2p-m-l) e^(i theta (l - m)).
LD radialPowDerivative(LD p, LD x0, LD y0, int i, int j) {
  const LD rho = std::hypot(x0, y0), theta = std::atan2(y0, x0);
  cl s = 0.0L;
  for (int a = 0; a <= i; ++a)
    for (int b = 0; b <= j; ++b) {
      const int m = a + b, l = i - a + j - b;
      s += binomial(i, a) * binomial(j, b) * sign(j - b) * falling(p, m) * falling(p, l) *
           std::pow(rho, 2 * p - m - l) * std::polar(1.0L, theta * (l - m));
    }
  return (ipow(j) * s).real();
}

/// d^i_x d^j_y log(z) at z0 = x + i y (d_y = i d_z): i^j (-1)^(n-1) (n-1)! z0^(-n), n = i + j >= 1.
/// Its real part is the derivative of log|z|, its imaginary part that of atan2(y, x).
cl logZDerivative(cl z0, int i, int j) {
  const int n = i + j;
  if (n == 0) return std::log(z0);
  return ipow(j) * sign(n - 1) * factorial(n - 1) * cpow(z0, -n);
}

Jet X(double x0, int order) { return Jet::variableX(x0, order); }
Jet Y(double y0, int order) { return Jet::variableY(y0, order); }

std::string atPoint(double x0, double y0) {
  std::ostringstream os;
  os.precision(17);
  os << " at (" << x0 << ", " << y0 << ")";
  return os.str();
}

// ---------------------------------------------------------------------------------------------
// Basics

TEST(JetBasics, ConstructorsAndAccessors) {
  const Jet c = Jet::constant(2.5, 4);
  EXPECT_EQ(c.order(), 4);
  EXPECT_EQ(c.size(), 15);
  EXPECT_EQ(c.value(), 2.5);
  for (int n = 1; n <= 4; ++n)
    for (int j = 0; j <= n; ++j) EXPECT_EQ(c.coeff(n - j, j), 0.0);
  const Jet x = Jet::variableX(-1.5, 3), y = Jet::variableY(0.25, 3);
  EXPECT_EQ(x.value(), -1.5);
  EXPECT_EQ(x.coeff(1, 0), 1.0);
  EXPECT_EQ(x.coeff(0, 1), 0.0);
  EXPECT_EQ(y.value(), 0.25);
  EXPECT_EQ(y.coeff(0, 1), 1.0);
  EXPECT_EQ(y.coeff(1, 0), 0.0);
  EXPECT_EQ(Jet::variableX(3.0, 0).size(), 1);
  EXPECT_EQ(Jet::size(Jet::kMaxOrder), Jet::kCapacity);
  // Storage order: by total degree, then by j.
  EXPECT_EQ(Jet::index(0, 0), 0);
  EXPECT_EQ(Jet::index(1, 0), 1);
  EXPECT_EQ(Jet::index(0, 1), 2);
  EXPECT_EQ(Jet::index(2, 0), 3);
  EXPECT_EQ(Jet::index(0, 10), 65);
  const Jet t = (x * x * y).truncated(2);
  EXPECT_EQ(t.order(), 2);
  EXPECT_DOUBLE_EQ(t.coeff(1, 1), 2.0 * -1.5);
  EXPECT_EQ(Jet().order(), 0);
  EXPECT_EQ(Jet().value(), 0.0);
  Jet m = Jet::constant(0.0, 2);
  m.coeff(1, 1) = 3.0;
  EXPECT_EQ(m.derivative(1, 1), 3.0);
}

TEST(JetBasics, CoefficientConventionIsPlainTaylor) {
  // f = x^3 y^2 at (x0, y0) = (2, -1): a_ij = C(3,i) C(2,j) x0^(3-i) y0^(2-j),
  // derivative(i, j) = a_ij i! j!.
  const int n = 6;
  const double x0 = 2.0, y0 = -1.0;
  const Jet x = X(x0, n), y = Y(y0, n);
  const Jet f = x * x * x * y * y;
  for (int d = 0; d <= n; ++d)
    for (int j = 0; j <= d; ++j) {
      const int i = d - j;
      const double a = (i <= 3 && j <= 2) ? dbl(binomial(3, i) * binomial(2, j)) *
                                                std::pow(x0, 3 - i) * std::pow(y0, 2 - j)
                                          : 0.0;
      EXPECT_EQ(f.coeff(i, j), a) << i << "," << j;
      EXPECT_EQ(f.derivative(i, j), a * dbl(factorial(i) * factorial(j))) << i << "," << j;
    }
}

TEST(JetBasics, InvalidUseThrowsInternalError) {
  EXPECT_THROW(Jet::constant(1.0, Jet::kMaxOrder + 1), carpus::InternalError);
  EXPECT_THROW(Jet::constant(1.0, -1), carpus::InternalError);
  const Jet a = X(1.0, 3), b = Y(1.0, 4);
  EXPECT_THROW(a + b, carpus::InternalError);
  EXPECT_THROW(a * b, carpus::InternalError);
  EXPECT_THROW(a / b, carpus::InternalError);
  EXPECT_THROW(carpus::detail::atan2(a, b), carpus::InternalError);
  EXPECT_THROW(a.coeff(3, 1), carpus::InternalError);
  EXPECT_THROW(a.coeff(-1, 0), carpus::InternalError);
  EXPECT_THROW(a.truncated(4), carpus::InternalError);
  EXPECT_THROW(a.derivative(11, 0), carpus::InternalError);
  EXPECT_THROW(a.derivative(2, -1), carpus::InternalError);
}

// ---------------------------------------------------------------------------------------------
// Arithmetic

TEST(JetArithmetic, RingIdentitiesAndScalars) {
  const int n = 8;
  const Jet x = X(0.7, n), y = Y(-0.4, n);
  const Jet a = 1.0 + 2.0 * x - y * y + x * y;
  const Jet b = 3.0 - x * x * y + 0.5 * y;
  expectJetsEqual((a + b) * (a - b), a * a - b * b, 1e-13, "(a+b)(a-b)");
  expectJetsEqual(a * b, b * a, 1e-13, "commutativity");
  expectJetsEqual((a * b) * x, a * (b * x), 1e-13, "associativity");
  expectJetsEqual(a * (b + x), a * b + a * x, 1e-13, "distributivity");
  expectJetsEqual((a * b) / b, a, 1e-13, "(a b) / b");
  expectJetsEqual((a / b) * b, a, 1e-13, "(a / b) b");
  expectJetsEqual((1.0 / b) * b, Jet::constant(1.0, n), 1e-13, "(1 / b) b");
  expectJetsEqual(2.0 / b, 2.0 * (1.0 / b), 1e-13, "2 / b");
  expectJetsEqual(a / 4.0, 0.25 * a, 0.0, "a / 4");
  expectJetsEqual(-a, 0.0 - a, 0.0, "unary minus");
  expectJetsEqual(5.0 - a, -(a - 5.0), 0.0, "s - a");
  expectJetsEqual(a + 2.0, 2.0 + a, 0.0, "a + s");
  Jet c = a;
  c += b;
  c -= 2.0 * b;
  c *= b;
  c /= b;
  c += 1.5;
  c -= 0.5;
  c *= 3.0;
  c /= 3.0;
  expectJetsEqual(c, a - b + 1.0, 1e-13, "compound assignment");
}

TEST(JetArithmetic, PolynomialsAreExact) {
  // (x + y)^2 = s0^2 + 2 s0 (dx + dy) + dx^2 + 2 dx dy + dy^2 with s0 = x0 + y0.
  const Jet x = X(1.25, 5), y = Y(-0.5, 5);
  const Jet s = (x + y) * (x + y);
  EXPECT_EQ(s.coeff(0, 0), 0.5625);
  EXPECT_EQ(s.coeff(1, 0), 1.5);
  EXPECT_EQ(s.coeff(0, 1), 1.5);
  EXPECT_EQ(s.coeff(2, 0), 1.0);
  EXPECT_EQ(s.coeff(1, 1), 2.0);
  EXPECT_EQ(s.coeff(0, 2), 1.0);
  for (int d = 3; d <= 5; ++d)
    for (int j = 0; j <= d; ++j) EXPECT_EQ(s.coeff(d - j, j), 0.0);
}

TEST(JetArithmetic, DivisionAgainstClosedForms) {
  // 1 / (x^2 + y^2) = (x^2 + y^2)^(-1); x / (x^2 + y^2) = Re(1/z), y / (x^2 + y^2) = -Im(1/z),
  // with d^i_x d^j_y (1/z) = i^j (-1)^n n! z^(-n-1).
  const int n = 8;
  for (const cd z0 : {cd(0.8, 0.6), cd(-1.3, 0.4), cd(-0.2, -0.9), cd(2.0, -3.0)}) {
    const double x0 = z0.real(), y0 = z0.imag();
    const Jet x = X(x0, n), y = Y(y0, n);
    const Jet r2 = x * x + y * y;
    expectDerivs(1.0 / r2, tabulate(n, [&](int i, int j) {
                   return radialPowDerivative(-1.0L, x0, y0, i, j);
                 }),
                 1e-12, "1/(x^2+y^2)" + atPoint(x0, y0));
    const auto inv = [&](int i, int j) {
      return ipow(j) * sign(i + j) * factorial(i + j) * cpow(cl(z0), -(i + j) - 1);
    };
    expectDerivs(x / r2, tabulate(n, [&](int i, int j) { return inv(i, j).real(); }), 1e-12,
                 "x/(x^2+y^2)" + atPoint(x0, y0));
    expectDerivs(y / r2, tabulate(n, [&](int i, int j) { return -inv(i, j).imag(); }), 1e-12,
                 "y/(x^2+y^2)" + atPoint(x0, y0));
  }
}

// ---------------------------------------------------------------------------------------------
// Elementary functions against closed forms

TEST(JetElementary, ExpOfProduct) {
  for (const int n : {6, 10})
    for (const auto& p : {std::pair{0.7, -0.4}, std::pair{-1.2, 0.9}, std::pair{0.3, 1.6}}) {
      const double x0 = p.first, y0 = p.second;
      expectDerivs(exp(X(x0, n) * Y(y0, n)), tabulate(n, [&](int i, int j) {
                     return expCxyDerivative(1.0L, x0, y0, i, j).real();
                   }),
                   1e-12, "exp(xy)" + atPoint(x0, y0));
      expectDerivs(exp(-2.0 * X(x0, n) * Y(y0, n)), tabulate(n, [&](int i, int j) {
                     return expCxyDerivative(-2.0L, x0, y0, i, j).real();
                   }),
                   1e-12, "exp(-2xy)" + atPoint(x0, y0));
    }
}

TEST(JetElementary, SinCosOfProduct) {
  // cos(xy) = Re exp(i xy), sin(xy) = Im exp(i xy).
  const int n = 8;
  for (const auto& p : {std::pair{0.7, -0.4}, std::pair{-1.2, 1.9}, std::pair{2.5, 1.1}}) {
    const double x0 = p.first, y0 = p.second;
    const Jet xy = X(x0, n) * Y(y0, n);
    const auto d = [&](int i, int j) { return expCxyDerivative(cl(0, 1), x0, y0, i, j); };
    expectDerivs(cos(xy), tabulate(n, [&](int i, int j) { return d(i, j).real(); }), 1e-12,
                 "cos(xy)" + atPoint(x0, y0));
    expectDerivs(sin(xy), tabulate(n, [&](int i, int j) { return d(i, j).imag(); }), 1e-12,
                 "sin(xy)" + atPoint(x0, y0));
  }
}

TEST(JetElementary, SinCosOfLinear) {
  const int n = 10;
  const double al = 1.3, be = -0.7;
  for (const double c : {0.0, 0.4, 2.0, -5.0, 100.0}) {
    const Jet s = al * X(0.2, n) + be * Y(-0.1, n) + c;
    const LD s0 = s.value();
    const auto d = [&](int i, int j, LD shift) {
      return std::pow(LD(al), i) * std::pow(LD(be), j) * std::sin(s0 + shift + (i + j) * kPiL / 2);
    };
    expectDerivs(sin(s), tabulate(n, [&](int i, int j) { return d(i, j, 0.0L); }), 1e-12,
                 "sin(linear), c = " + std::to_string(c));
    expectDerivs(cos(s), tabulate(n, [&](int i, int j) { return d(i, j, kPiL / 2); }), 1e-12,
                 "cos(linear), c = " + std::to_string(c));
    expectJetsEqual(sin(s) * sin(s) + cos(s) * cos(s), Jet::constant(1.0, n), 1e-13,
                    "sin^2 + cos^2");
  }
}

TEST(JetElementary, LogOfOnePlusXSquaredPlusY) {
  // f = log(A + x^2), A = 1 + y, x^2 + A = (x - a)(x + a), a = i sqrt(A):
  //   d^i_x f = (-1)^(i-1) (i-1)! ((x-a)^-i + (x+a)^-i),                              j = 0,
  //   d^j_y f = (-1)^(j-1) (j-1)! (x-a)^-j (x+a)^-j, then Leibniz in x,               j >= 1.
  const int n = 8;
  for (const auto& p : {std::pair{0.4, 0.3}, std::pair{-1.1, -0.5}, std::pair{2.0, 4.0}}) {
    const double x0 = p.first, y0 = p.second;
    const cl a(0.0L, std::sqrt(1.0L + y0));
    const cl u = LD(x0) - a, v = LD(x0) + a;
    const auto d = [&](int i, int j) -> LD {
      if (j == 0) {
        if (i == 0) return std::log(1.0L + LD(x0) * x0 + y0);
        return sign(i - 1) * factorial(i - 1) * (cpow(u, -i) + cpow(v, -i)).real();
      }
      cl s = 0.0L;
      for (int m = 0; m <= i; ++m)
        s += binomial(i, m) * falling(-j, m) * cpow(u, -j - m) * falling(-j, i - m) *
             cpow(v, -j - i + m);
      return sign(j - 1) * factorial(j - 1) * s.real();
    };
    const Jet x = X(x0, n), y = Y(y0, n);
    expectDerivs(log(1.0 + x * x + y), tabulate(n, d), 1e-12, "log(1+x^2+y)" + atPoint(x0, y0));
  }
}

// Composing through x^2 + y^2 is the least well-conditioned case: the composed series in
// h = x^2 + y^2 - r0^2 converges on a smaller polydisk than the function itself, so the terms
// cancel. Entrywise 1e-12 holds to order 6 (measured <= 5e-13); at orders 7..10 the entries that
// are small within their order lose a few more digits (measured up to 4e-12 at order 8, 1.4e-11 at
// order 10) while the order's norm stays <= 2e-13, which is what the order-10 checks assert
// (floor 1: error relative to the largest derivative of the same order).
TEST(JetElementary, LogOfRadius) {
  // 0.5 log(x^2 + y^2) = Re log z.
  for (const auto& [n, floor] : {std::pair{6, 1e-3}, std::pair{10, 1.0}})
    for (const cd z0 : {cd(0.9, 0.6), cd(-1.3, 0.4), cd(-0.2, -0.9), cd(5.0, -3.0)}) {
      const Jet x = X(z0.real(), n), y = Y(z0.imag(), n);
      expectDerivs(0.5 * log(x * x + y * y), tabulate(n, [&](int i, int j) {
                     return logZDerivative(cl(z0), i, j).real();
                   }),
                   1e-12, "log|z|" + atPoint(z0.real(), z0.imag()), floor);
    }
}

TEST(JetElementary, PowOfRadiusSquared) {
  for (const auto& [n, floor] : {std::pair{6, 1e-3}, std::pair{10, 1.0}})
    for (const double p : {1.3, -0.7, 2.5, 0.5, 3.0})
      for (const cd z0 : {cd(0.8, 0.6), cd(-1.3, 0.4), cd(-0.2, -0.9), cd(1.5, -2.5)}) {
        const double x0 = z0.real(), y0 = z0.imag();
        const Jet x = X(x0, n), y = Y(y0, n);
        const Derivs want =
            tabulate(n, [&](int i, int j) { return radialPowDerivative(p, x0, y0, i, j); });
        const std::string what = "pow(x^2+y^2, " + std::to_string(p) + ")" + atPoint(x0, y0);
        expectDerivs(pow(x * x + y * y, p), want, 1e-12, what, floor);
        if (p == 0.5) expectDerivs(sqrt(x * x + y * y), want, 1e-12, "sqrt " + what, floor);
      }
}

TEST(JetElementary, PowAndSqrtOfLinear) {
  // (al x + be y + c)^e: al^i be^j (e)_n c^(e-n), including exponents where the series terminates.
  const int n = 10;
  const double al = 0.6, be = -1.4;
  struct Case {
    double e, c;
  };
  for (const Case k : {Case{1.3, 2.0}, Case{-2.5, 0.7}, Case{0.5, 3.0}, Case{3.0, -1.5},
                       Case{-2.0, -0.8}, Case{2.0, 0.0}, Case{0.0, 1.7}, Case{7.0, 0.0}}) {
    const Jet s = al * X(0.0, n) + be * Y(0.0, n) + k.c;
    const auto d = [&](int i, int j) -> LD {
      const LD f = falling(k.e, i + j);
      if (f == 0.0L) return 0.0L;
      return std::pow(LD(al), i) * std::pow(LD(be), j) * f * std::pow(LD(k.c), LD(k.e) - (i + j));
    };
    const std::string what =
        "pow(linear, " + std::to_string(k.e) + "), s0 = " + std::to_string(k.c);
    expectDerivs(pow(s, k.e), tabulate(n, d), 1e-12, what, 0.0);
    if (k.e == 0.5) expectDerivs(sqrt(s), tabulate(n, d), 1e-12, "sqrt" + what, 0.0);
  }
}

TEST(JetElementary, AtanAroundAnyValue) {
  // atan^(m)(s) = Im((-1)^(m-1) (m-1)! (s - i)^-m): partial fractions of 1 / (1 + s^2).
  const int n = 10;
  const double al = 0.9, be = 1.7;
  for (const double c : {0.0, 0.5, -1.0, -3.0, 40.0, 1e3}) {
    const Jet s = al * X(0.1, n) + be * Y(-0.2, n) + c;
    const LD s0 = s.value();
    const auto d = [&](int i, int j) {
      const int m = i + j;
      const LD dm = m == 0 ? std::atan(s0)
                           : sign(m - 1) * factorial(m - 1) * cpow(cl(s0, -1.0L), -m).imag();
      return std::pow(LD(al), i) * std::pow(LD(be), j) * dm;
    };
    expectDerivs(atan(s), tabulate(n, d), 1e-12, "atan(linear), s0 = " + std::to_string(dbl(s0)));
  }
  // A non-linear argument: atan(y / x) = atan2(y, x) for x0 > 0 (well conditioned for |y0| <~ x0;
  // for |y0 / x0| >> 1 the composition through y / x loses about log10|y0 / x0| digits per order).
  for (const cd z0 : {cd(0.8, 0.6), cd(1.5, -0.7), cd(4.0, 0.1)}) {
    const Jet x = X(z0.real(), n), y = Y(z0.imag(), n);
    expectDerivs(atan(y / x),
                 tabulate(n, [&](int i, int j) { return logZDerivative(cl(z0), i, j).imag(); }),
                 1e-12, "atan(y/x)" + atPoint(z0.real(), z0.imag()));
  }
}

/// Derivatives of the logistic function s(t) = 1 / (1 + e^-t): s^(m) = P_m(s) with P_0 = s,
/// P_(m+1)(s) = P_m'(s) s (1 - s). Evaluated in long double.
LD logisticDerivative(LD t, int m) {
  std::vector<LD> p = {0.0L, 1.0L};  // coefficients of P in powers of s
  for (int k = 0; k < m; ++k) {
    std::vector<LD> q(p.size() + 1, 0.0L);
    for (std::size_t e = 1; e < p.size(); ++e) {  // d/ds (p_e s^e) * (s - s^2)
      q[e] += p[e] * static_cast<LD>(e);
      q[e + 1] -= p[e] * static_cast<LD>(e);
    }
    p = q;
  }
  const LD s = 1.0L / (1.0L + std::exp(-t));
  LD v = 0.0L;
  for (std::size_t e = p.size(); e-- > 0;) v = v * s + p[e];
  return v;
}

TEST(JetElementary, Logistic) {
  const int n = 8;
  const double al = 1.1, be = -0.6;
  for (const double c : {0.0, 0.8, -1.5}) {
    const Jet t = al * X(0.3, n) + be * Y(0.2, n) + c;
    const LD t0 = t.value();
    expectDerivs(1.0 / (1.0 + exp(-t)), tabulate(n, [&](int i, int j) {
                   return std::pow(LD(al), i) * std::pow(LD(be), j) * logisticDerivative(t0, i + j);
                 }),
                 1e-12, "logistic, t0 = " + std::to_string(dbl(t0)));
  }
}

// ---------------------------------------------------------------------------------------------
// atan2

TEST(JetAtan2, AllQuadrants) {
  for (const double r : {1e-90, 0.05, 1.0, 7.0, 1e90})
    for (int k = -12; k <= 12; ++k) {  // every 15 degrees including both axes and +-pi
      const int n = std::abs(std::log10(r)) > 10 ? 3 : 8;  // keep r^-n within double range
      const double th = k * kPi / 12;
      const double x0 = r * std::cos(th), y0 = r * std::sin(th);
      const Jet a = atan2(Y(y0, n), X(x0, n));
      EXPECT_EQ(a.value(), std::atan2(y0, x0));
      expectDerivs(a, tabulate(n, [&](int i, int j) {
                     return logZDerivative(cl(x0, y0), i, j).imag();
                   }),
                   1e-12, "atan2" + atPoint(x0, y0));
    }
}

TEST(JetAtan2, NearNegativeRealAxis) {
  const int n = 8;
  for (const double y0 : {1e-9, -1e-9, 1e-300, -1e-300, 0.0, -0.0}) {
    const double x0 = -2.0;
    const Jet a = atan2(Y(y0, n), X(x0, n));
    EXPECT_EQ(a.value(), std::atan2(y0, x0));
    EXPECT_NEAR(std::abs(a.value()), kPi, 1e-9);
    expectDerivs(a, tabulate(n, [&](int i, int j) {
                   return logZDerivative(cl(x0, y0), i, j).imag();
                 }),
                 1e-12, "atan2" + atPoint(x0, y0));
    // The derivatives are continuous across the cut: theta(x, -y) = -theta(x, y) + const, so
    // d_ij theta(x0, -y0) = (-1)^(j+1) d_ij theta(x0, y0).
    const Jet b = atan2(Y(-y0, n), X(x0, n));
    for (int d = 1; d <= n; ++d)
      for (int j = 0; j <= d; ++j)
        EXPECT_NEAR(a.derivative(d - j, j), b.derivative(d - j, j) * (j % 2 ? 1.0 : -1.0),
                    1e-13 * dbl(factorial(d)) * std::pow(0.5, d));
  }
  const Jet up = atan2(Y(0.0, 4), X(-1.0, 4)), down = atan2(Y(-0.0, 4), X(-1.0, 4));
  EXPECT_EQ(up.value(), kPi);
  EXPECT_EQ(down.value(), -kPi);
  for (int d = 1; d <= 4; ++d)
    for (int j = 0; j <= d; ++j) EXPECT_EQ(up.coeff(d - j, j), down.coeff(d - j, j));
  EXPECT_EQ(up.derivative(0, 1), -1.0);  // d/dy atan2 = x / r^2
  EXPECT_EQ(up.derivative(1, 0), 0.0);   // d/dx atan2 = -y / r^2
}

TEST(JetAtan2, ComposedArgumentsAllQuadrants) {
  // For jets g, h: |(h, g)| cos(atan2(g, h)) = h, |(h, g)| sin(atan2(g, h)) = g, and
  // atan2(g, h) = atan(g / h) + const where h0 > 0.
  const int n = 8;
  for (int k = 0; k < 16; ++k) {
    const double th = -kPi + (k + 0.5) * 2 * kPi / 16;
    const Jet x = X(0.3, n), y = Y(-0.2, n);
    const Jet h = std::cos(th) + 0.3 * x * y - 0.2 * y * y + 0.1 * x;
    const Jet g = std::sin(th) + x * x * y + 0.4 * y - 0.2 * x;
    const Jet a = atan2(g, h);
    EXPECT_EQ(a.value(), std::atan2(g.value(), h.value()));
    const Jet rad = sqrt(g * g + h * h);
    expectJetsEqual(rad * cos(a), h, 1e-13, "r cos(atan2), k = " + std::to_string(k));
    expectJetsEqual(rad * sin(a), g, 1e-13, "r sin(atan2), k = " + std::to_string(k));
    if (h.value() > std::abs(g.value())) {  // atan(g / h) is ill-conditioned for |g / h| >> 1
      Jet b = atan(g / h);
      b += a.value() - b.value();
      expectJetsEqual(a, b, 1e-13, "atan2 vs atan, k = " + std::to_string(k));
    }
  }
}

TEST(JetAtan2, OriginGivesNaNDerivatives) {
  const Jet a = atan2(Y(0.0, 3), X(0.0, 3));
  EXPECT_EQ(a.value(), 0.0);
  EXPECT_TRUE(std::isnan(a.derivative(1, 0)));
}

// ---------------------------------------------------------------------------------------------
// Composition

using UniDerivs = std::vector<double>;  // f(a0), f'(a0), ...

TEST(JetCompose, GenericComposeMatchesBuiltins) {
  const int n = 8;
  const Jet x = X(0.4, n), y = Y(0.7, n);
  const Jet g = 0.5 + x * y - 0.3 * x * x + 0.2 * y;
  const double g0 = g.value();
  UniDerivs e(n + 1), s(n + 1), l(n + 1), r(n + 1);
  for (int k = 0; k <= n; ++k) {
    const auto K = static_cast<std::size_t>(k);
    e[K] = std::exp(g0);
    s[K] = std::sin(g0 + k * kPi / 2);
    l[K] = k == 0 ? std::log(g0) : dbl(sign(k - 1) * factorial(k - 1)) * std::pow(g0, -k);
    r[K] = dbl(factorial(k)) * std::pow(1.0 - g0, -k - 1);  // 1 / (1 - t)
  }
  using carpus::detail::compose;
  expectJetsEqual(compose(g, e.data()), exp(g), 1e-13, "compose exp");
  expectJetsEqual(compose(g, s.data()), sin(g), 1e-13, "compose sin");
  expectJetsEqual(compose(g, l.data()), log(g), 1e-13, "compose log");
  expectJetsEqual(compose(g, r.data()), 1.0 / (1.0 - g), 1e-13, "compose 1/(1-t)");
}

TEST(JetCompose, Associativity) {
  // (f o g) o a == f o (g o a): the univariate derivatives of f o g come from a 1-D jet.
  const int n = 8;
  const Jet x = X(-0.3, n), y = Y(0.6, n);
  const Jet a = 0.2 + x * y + 0.5 * x - 0.4 * y * y;
  const double a0 = a.value();
  // g = sin, f = exp: derivatives of g at a0, of f at g(a0).
  UniDerivs dg(n + 1), df(n + 1);
  for (int k = 0; k <= n; ++k) {
    dg[static_cast<std::size_t>(k)] = std::sin(a0 + k * kPi / 2);
    df[static_cast<std::size_t>(k)] = std::exp(std::sin(a0));
  }
  using carpus::detail::compose;
  const Jet t = Jet::variableX(a0, n);
  const Jet fg1 = compose(compose(t, dg.data()), df.data());  // 1-D jet of exp(sin(t)) at a0
  UniDerivs dfg(n + 1);
  for (int k = 0; k <= n; ++k) dfg[static_cast<std::size_t>(k)] = fg1.derivative(k, 0);
  // Known derivatives of exp(sin t): e^s, e^s c, e^s (c^2 - s), e^s c (c^2 - 3 s - 1).
  const double es = std::exp(std::sin(a0)), s0 = std::sin(a0), c0 = std::cos(a0);
  EXPECT_NEAR(dfg[0], es, 1e-15 * es);
  EXPECT_NEAR(dfg[1], es * c0, 1e-14 * es);
  EXPECT_NEAR(dfg[2], es * (c0 * c0 - s0), 1e-14 * es);
  EXPECT_NEAR(dfg[3], es * c0 * (c0 * c0 - 3 * s0 - 1), 1e-14 * es);
  expectJetsEqual(compose(compose(a, dg.data()), df.data()), compose(a, dfg.data()), 1e-13,
                  "(f o g) o a");
  expectJetsEqual(exp(sin(a)), compose(a, dfg.data()), 1e-13, "exp(sin(a))");
}

TEST(JetCompose, InverseFunctionsRoundTrip) {
  const int n = 10;
  const Jet x = X(0.35, n), y = Y(-0.25, n);
  const Jet g = 1.3 + x * y + 0.4 * x - 0.6 * y * y + x * x * x;
  expectJetsEqual(exp(log(g)), g, 1e-13, "exp(log g)");
  expectJetsEqual(log(exp(g)), g, 1e-13, "log(exp g)");
  expectJetsEqual(sqrt(g) * sqrt(g), g, 1e-13, "sqrt(g)^2");
  expectJetsEqual(pow(pow(g, 1.7), 1.0 / 1.7), g, 1e-13, "pow(pow(g, 1.7), 1/1.7)");
  expectJetsEqual(pow(g, 2.6), pow(g, 1.3) * pow(g, 1.3), 1e-13, "g^2.6");
  expectJetsEqual(pow(g, -1.0), 1.0 / g, 1e-13, "g^-1");
  expectJetsEqual(pow(g, 3.0), g * g * g, 1e-13, "g^3");
  const Jet g2 = g - 0.9;  // tan is well-conditioned only away from its poles: g2(0) = 0.46
  expectJetsEqual(atan(sin(g2) / cos(g2)), g2, 1e-13, "atan(tan g)");
  expectJetsEqual(atan2(sin(g), cos(g)), g, 1e-13, "atan2(sin g, cos g)");
  expectJetsEqual(exp(g) * exp(-g), Jet::constant(1.0, n), 1e-13, "exp(g) exp(-g)");
}

TEST(JetCompose, NestedFunctionsAgainstCauchyReference) {
  // Each function is written twice, for jets and for std::complex<long double>; the reference
  // derivatives come from the Cauchy integral formula on a torus of radius r about (x0, y0), r
  // about half the radius of analyticity of the principal-branch complex extension.
  const int n = 8;
  const double x0 = 0.4, y0 = 0.3;
  const auto check = [&](auto f, auto fc, LD r, const std::string& what) {
    expectDerivs(f(X(x0, n), Y(y0, n)), cauchyDerivs(fc, x0, y0, r, n), 1e-12, what);
  };
  check([](auto x, auto y) { return exp(sin(x * y) + cos(x)); },
        [](cl x, cl y) { return std::exp(std::sin(x * y) + std::cos(x)); }, 1.0L,
        "exp(sin(xy) + cos x)");
  check([](auto x, auto y) { return log(1.0 + x * x + y); },
        [](cl x, cl y) { return std::log(1.0L + x * x + y); }, 0.5L, "log(1 + x^2 + y)");
  check([](auto x, auto y) { return atan(x * y + 0.3 * x - y); },
        [](cl x, cl y) { return std::atan(x * y + 0.3L * x - y); }, 0.45L, "atan(xy + 0.3x - y)");
  check([](auto x, auto y) { return sqrt(2.0 + x * y + y * y); },
        [](cl x, cl y) { return std::sqrt(2.0L + x * y + y * y); }, 0.8L, "sqrt(2 + xy + y^2)");
  check([](auto x, auto y) { return pow(1.5 + x - y * y, -1.7); },
        [](cl x, cl y) { return std::pow(1.5L + x - y * y, -1.7L); }, 0.45L,
        "pow(1.5 + x - y^2, -1.7)");
  check([](auto x, auto y) { return 1.0 / (1.0 + exp(x * y - y)); },
        [](cl x, cl y) { return 1.0L / (1.0L + std::exp(x * y - y)); }, 1.0L,
        "1/(1 + exp(xy - y))");
  check([](auto x, auto y) { return x / (1.0 + x * x + y * y) - cos(y) * 2.0; },
        [](cl x, cl y) { return x / (1.0L + x * x + y * y) - std::cos(y) * 2.0L; }, 0.5L,
        "x/(1 + x^2 + y^2) - 2 cos y");
  check([](auto x, auto y) { return sin(exp(x) * log(2.0 + y)); },
        [](cl x, cl y) { return std::sin(std::exp(x) * std::log(2.0L + y)); }, 1.0L,
        "sin(e^x log(2 + y))");
}

// ---------------------------------------------------------------------------------------------
// Complex jets

/// Checks d_y F = i d_x F at every order (Cauchy-Riemann): D_(i, j+1) = i D_(i+1, j). The error is
/// relative to the size of the order-(d+1) derivatives, floored by 1e-3 times the (floored) size
/// of the order-d ones (for terminating series such as z^3).
void expectHolomorphic(const ComplexJet& f, double tol, const std::string& what) {
  double scale = std::abs(f.value());
  for (int d = 0; d < f.order(); ++d) {
    double s = 0.0;
    for (int j = 0; j <= d + 1; ++j) s = std::max(s, std::abs(f.derivative(d + 1 - j, j)));
    scale = std::max(s, 1e-3 * scale);
    for (int j = 0; j <= d; ++j) {
      const int i = d - j;
      EXPECT_LE(std::abs(f.derivative(i, j + 1) - cd(0, 1) * f.derivative(i + 1, j)), tol * scale)
          << what << " at (" << i << ", " << j << ")";
    }
  }
}

/// Relative error of every derivative; where the wanted derivatives of an order vanish (terminating
/// series) relative to 1e-3 times the floored size of the previous order.
void expectComplexDerivs(const ComplexJet& got, const std::function<cl(int, int)>& want,
                         double tol, const std::string& what) {
  double scale = 0.0;
  for (int d = 0; d <= got.order(); ++d) {
    double s = 0.0;
    for (int j = 0; j <= d; ++j) s = std::max(s, std::abs(dbl(want(d - j, j))));
    scale = std::max(s, 1e-3 * scale);
    for (int j = 0; j <= d; ++j) {
      const int i = d - j;
      const cd w = dbl(want(i, j)), g = got.derivative(i, j);
      EXPECT_LE(std::abs(g - w), tol * std::max(std::abs(w), 1e-3 * scale))
          << what << ": d^" << d << "/dx^" << i << "dy^" << j << " got " << g << " want " << w;
    }
  }
}

TEST(JetComplex, PowerMatchesAnalyticDerivatives) {
  // d^i_x d^j_y z^e = i^j (e)_n z0^(e-n), principal branch (std::pow).
  const int n = 8;
  std::vector<cd> points;
  for (int k = -8; k <= 8; ++k) points.push_back(std::polar(1.3, k * kPi / 8 + 0.1));
  for (const double y0 : {1e-7, -1e-7, 1e-300, -1e-300, 0.0, -0.0}) points.emplace_back(-0.8, y0);
  points.emplace_back(0.0, 2.0);
  points.emplace_back(0.0, -0.5);
  points.emplace_back(3.0, 0.0);
  points.emplace_back(1e-3, 2e-3);
  points.emplace_back(40.0, -70.0);
  for (const double e : {1.3, -0.6, 2.5, 0.5, 3.0, -2.0, 1.0 / 3.0, 0.0})
    for (const cd z0 : points) {
      const ComplexJet z = ComplexJet::variableZ(z0, n);
      const ComplexJet p = pow(z, e);
      const std::string what = "z^" + std::to_string(e) + atPoint(z0.real(), z0.imag());
      EXPECT_LE(std::abs(p.value() - std::pow(z0, e)), 1e-14 * std::abs(std::pow(z0, e))) << what;
      expectComplexDerivs(
          p,
          [&](int i, int j) {
            return ipow(j) * falling(e, i + j) * std::pow(cl(z0), LD(e) - (i + j));
          },
          1e-13, what);
      expectHolomorphic(p, 1e-14, what);
      // First derivatives: d/dx = e z^(e-1), d/dy = i e z^(e-1).
      const cd dz = e * std::pow(z0, e - 1);
      EXPECT_LE(std::abs(p.derivative(1, 0) - dz), 1e-14 * std::abs(dz)) << what;
      EXPECT_LE(std::abs(p.derivative(0, 1) - cd(0, 1) * dz), 1e-14 * std::abs(dz)) << what;
    }
}

TEST(JetComplex, PowerBranchMatchesStdPowAcrossTheCut) {
  // On the negative real axis the sign of a zero imaginary part selects the side, as in std::pow:
  // the two sides give conjugate values and derivatives.
  const int n = 6;
  for (const double e : {0.5, 1.3, -0.6}) {
    const cd up(-2.0, 0.0), down(-2.0, -0.0);
    const ComplexJet pu = pow(ComplexJet::variableZ(up, n), e);
    const ComplexJet pd = pow(ComplexJet::variableZ(down, n), e);
    EXPECT_LE(std::abs(pu.value() - std::pow(up, e)), 1e-15 * std::abs(pu.value()));
    EXPECT_LE(std::abs(pd.value() - std::pow(down, e)), 1e-15 * std::abs(pd.value()));
    // arg = e pi reduced to (-pi, pi] on the upper side, its negative on the lower side.
    EXPECT_NEAR(std::arg(pu.value()), std::remainder(e * kPi, 2 * kPi), 1e-15);
    EXPECT_NEAR(std::arg(pd.value()), -std::remainder(e * kPi, 2 * kPi), 1e-15);
    for (int d = 0; d <= n; ++d)
      for (int j = 0; j <= d; ++j) {
        const cd a = pu.derivative(d - j, j), b = pd.derivative(d - j, j);
        const cd mirrored = std::conj(b) * (j % 2 ? -1.0 : 1.0);  // d_y flips sign under y -> -y
        EXPECT_LE(std::abs(a - mirrored), 1e-14 * std::abs(a)) << e << " " << d - j << "," << j;
      }
  }
}

TEST(JetComplex, ArithmeticExpAndConstants) {
  const int n = 8;
  const cd z0(0.6, -1.1), c(0.7, 0.4);
  const ComplexJet z = ComplexJet::variableZ(z0, n);
  // exp(c z): c^n i^j exp(c z0).
  const ComplexJet e = exp(z * c);
  expectComplexDerivs(
      e, [&](int i, int j) { return cpow(cl(c), i + j) * ipow(j) * std::exp(cl(c) * cl(z0)); },
      1e-13, "exp(c z)");
  expectHolomorphic(e, 1e-14, "exp(c z)");
  // Polynomial: (z + c)(z - c) c + 2 z = c z^2 + 2 z - c^3.
  const ComplexJet q =
      (z + ComplexJet::constant(c, n)) * (z - ComplexJet::constant(c, n)) * c + 2.0 * z;
  const cl zl(z0), cL(c);
  expectComplexDerivs(
      q,
      [&](int i, int j) -> cl {
        const int m = i + j;
        const cl dm = m == 0   ? cL * zl * zl + 2.0L * zl - cL * cL * cL
                      : m == 1 ? 2.0L * cL * zl + 2.0L
                      : m == 2 ? 2.0L * cL
                               : 0.0L;
        return ipow(j) * dm;
      },
      1e-15, "quadratic");
  expectHolomorphic(q, 1e-15, "quadratic");
  const ComplexJet zz = z * z, z2 = pow(z, 2.0);
  for (int d = 0; d <= n; ++d)
    for (int j = 0; j <= d; ++j)
      EXPECT_LE(std::abs(zz.derivative(d - j, j) - z2.derivative(d - j, j)), 1e-15) << d << j;
  EXPECT_EQ((-z).value(), -z0);
  EXPECT_EQ((z + c).value(), z0 + c);
  EXPECT_LE(std::abs((c + z - c).value() - z0), 1e-15);
  EXPECT_LE(std::abs((c - z).value() - (c - z0)), 0.0);
  EXPECT_LE(std::abs((c - z).coeff(0, 1) + cd(0.0, 1.0)), 0.0);
  EXPECT_EQ((c * z).value(), c * z0);
  EXPECT_EQ((z * 2.0).value(), 2.0 * z0);
  EXPECT_EQ((2.0 * z).value(), 2.0 * z0);
  const Jet two = Jet::constant(2.0, n);
  EXPECT_EQ((z * two).value(), 2.0 * z0);
  EXPECT_EQ((two * z).value(), 2.0 * z0);
  EXPECT_EQ(z.coeff(1, 0), cd(1.0, 0.0));
  EXPECT_EQ(z.coeff(0, 1), cd(0.0, 1.0));
}

/// Derivatives f^(k)(z0), k = 0..order, of a holomorphic f by the Cauchy integral on |z - z0| = r
/// (trapezoidal rule, m nodes, long double).
std::vector<cl> cauchyDerivs1D(const std::function<cl(cl)>& f, cl z0, LD r, int order,
                               int m = 128) {
  std::vector<cl> out(static_cast<std::size_t>(order + 1));
  for (int k = 0; k <= order; ++k) {
    cl s = 0.0L;
    for (int a = 0; a < m; ++a) {
      const cl w = std::polar(1.0L, 2 * kPiL * a / m);
      s += f(z0 + r * w) * std::conj(cpow(w, k));
    }
    out[static_cast<std::size_t>(k)] = s / LD(m) / std::pow(r, k) * factorial(k);
  }
  return out;
}

TEST(JetComplex, PowerOfComposedArgument) {
  // w = z^2 + c, w^e (principal branch), including points where w0 is close to the cut.
  const int n = 8;
  const cd c(0.3, 0.8);
  for (const cd z0 : {cd(0.9, 0.2), cd(-0.7, 0.9), cd(-1.2, -0.6), cd(0.4, -1.5)}) {
    const ComplexJet z = ComplexJet::variableZ(z0, n);
    const ComplexJet w = z * z + c;
    for (const double e : {1.3, -0.6, 0.5}) {
      const ComplexJet p = pow(w, e);
      const std::string what = "(z^2+c)^" + std::to_string(e) + atPoint(z0.real(), z0.imag());
      EXPECT_LE(std::abs(p.value() - std::pow(z0 * z0 + c, e)),
                1e-14 * std::abs(std::pow(z0 * z0 + c, e)))
          << what;
      // Reference: w^e = w0^e (w / w0)^e near z0 (principal branches), which moves the cut of the
      // reference away from w0, so the Cauchy circle is limited only by the zero of w; its radius
      // is 0.4 of the (linearised) distance to it.
      const cl w0 = cl(z0) * cl(z0) + cl(c), w0e = std::pow(w0, LD(e));
      const LD dist = std::abs(w0) / std::abs(2.0L * cl(z0));
      const auto ref = [&](cl t) { return w0e * std::pow((t * t + cl(c)) / w0, LD(e)); };
      const std::vector<cl> d = cauchyDerivs1D(ref, cl(z0), 0.4L * dist, n);
      expectComplexDerivs(
          p, [&](int i, int j) { return ipow(j) * d[static_cast<std::size_t>(i + j)]; }, 1e-12,
          what);
      expectHolomorphic(p, 1e-14, what);
    }
  }
}

}  // namespace
