// Uniform tensor-product B-spline basis on [-1, 1]^2 (internal).
// Degree p, m control points per direction, knot spacing h = 2 / (m - p), knots -1 + (i - p) h.
#pragma once

#include <algorithm>
#include <cmath>

namespace carpus::detail {

constexpr int kMaxDegree = 9;

struct BSplineBasis1D {
  int degree = 3;
  int nControl = 5;
  double ih = 1.0;  ///< inverse knot spacing (m - p) / 2 (exact; the spacing 2 / (m - p) often is not)

  BSplineBasis1D() = default;
  BSplineBasis1D(int p, int m) : degree(p), nControl(m), ih(0.5 * (m - p)) {}

  /// Values (and optionally first/second derivatives w.r.t. u) of the degree+1 basis functions
  /// non-zero at u; returns the index of the first one. u is clamped to [-1, 1].
  int evaluate(double u, double* N, double* dN = nullptr, double* ddN = nullptr) const {
    return evaluateT<-1>(u, N, dN, ddN);
  }

  /// evaluate() with the degree known at compile time (P == degree), or P = -1: the hot paths of a
  /// cubic surface then carry only the closed form below, not the general recursion as well.
  template <int P>
  [[gnu::always_inline]] int evaluateT(double u, double* N, double* dN = nullptr, double* ddN = nullptr) const {
    const int p = P >= 0 ? P : degree;
    const int nSpans = nControl - p;
    const double y = (std::clamp(u, -1.0, 1.0) + 1.0) * ih;  // >= 0, so truncation is floor
    const int span = std::min(nSpans - 1, static_cast<int>(y));
    const double x = y - span;
    if (p == 3) {  // closed form of the uniform cubic basis (decided at compile time when P >= 0)
      const double x2 = x * x, x3 = x2 * x, omx = 1.0 - x;
      constexpr double sixth = 1.0 / 6.0;
      N[0] = omx * omx * omx * sixth;
      N[1] = (3 * x3 - 6 * x2 + 4) * sixth;
      N[2] = (-3 * x3 + 3 * x2 + 3 * x + 1) * sixth;
      N[3] = x3 * sixth;
      if (dN) {
        dN[0] = -0.5 * omx * omx * ih;
        dN[1] = (1.5 * x2 - 2 * x) * ih;
        dN[2] = (-1.5 * x2 + x + 0.5) * ih;
        dN[3] = 0.5 * x2 * ih;
      }
      if (ddN) {
        const double ih2 = ih * ih;
        ddN[0] = omx * ih2;
        ddN[1] = (3 * x - 2) * ih2;
        ddN[2] = (1 - 3 * x) * ih2;
        ddN[3] = x * ih2;
      }
      return span;
    }
    // table[d][a]: degree-d functions a = 0..d non-zero on the span, local coordinate x in [0, 1].
    double table[kMaxDegree + 1][kMaxDegree + 1];
    table[0][0] = 1.0;
    for (int d = 1; d <= p; ++d) {
      for (int a = 0; a <= d; ++a) {
        const double left = a >= 1 ? table[d - 1][a - 1] : 0.0;
        const double right = a <= d - 1 ? table[d - 1][a] : 0.0;
        table[d][a] = ((x - a + d) * left + (a + 1 - x) * right) / d;
      }
    }
    for (int a = 0; a <= p; ++a) N[a] = table[p][a];
    if (dN) {
      for (int a = 0; a <= p; ++a) {
        const double left = (p >= 1 && a >= 1) ? table[p - 1][a - 1] : 0.0;
        const double right = (p >= 1 && a <= p - 1) ? table[p - 1][a] : 0.0;
        dN[a] = p >= 1 ? (left - right) * ih : 0.0;
      }
    }
    if (ddN) {
      for (int a = 0; a <= p; ++a) {
        if (p < 2) {
          ddN[a] = 0;
          continue;
        }
        auto at = [&](int i) { return (i >= 0 && i <= p - 2) ? table[p - 2][i] : 0.0; };
        ddN[a] = (at(a - 2) - 2.0 * at(a - 1) + at(a)) * (ih * ih);
      }
    }
    return span;
  }
};

}  // namespace carpus::detail
