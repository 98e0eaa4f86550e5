#include "carpus/surface/continuity.h"

#include <cmath>
#include <random>

#include "bspline.h"
#include "carpus/surface/error.h"
#include "jet.h"

namespace carpus {
namespace {

using detail::ComplexJet;
using detail::Jet;

// Blend b(r) on a jet r (same formula as BlendFunction::evaluate).
Jet blendJet(const BlendFunction& B, const Jet& r) {
  const int n = r.order();
  if (r.value() <= B.r0()) return Jet::constant(1.0, n);
  if (r.value() >= B.r1()) return Jet::constant(0.0, n);
  const Jet x = (r - B.r0()) / (B.r1() - B.r0());
  if (B.k() != kSmoothInfinity) {
    const int k = B.k();
    const Jet y = 1.0 - x;
    Jet sum = Jet::constant(0.0, n), yj = Jet::constant(1.0, n);
    double binom = 1;  // C(k + j, j)
    for (int j = 0; j <= k; ++j) {
      if (j > 0) binom = binom * (k + j) / j;
      sum = sum + binom * yj;
      yj = yj * y;
    }
    Jet xk1 = Jet::constant(1.0, n);
    for (int i = 0; i <= k; ++i) xk1 = xk1 * x;
    return 1.0 - xk1 * sum;
  }
  const Jet g = 2.0 * (pow(1.0 - x, -0.5) - pow(x, -0.5));
  if (g.value() > 700) return Jet::constant(0.0, n);
  return 1.0 / (1.0 + exp(g));
}

// Uniform B-spline basis on a jet argument: values of the degree+1 functions of the value's span.
int basisJet(const detail::BSplineBasis1D& B, const Jet& u, std::vector<Jet>& N) {
  const int p = B.degree;
  const int nSpans = B.nControl - p;
  const double y0 = (std::clamp(u.value(), -1.0, 1.0) + 1.0) * B.ih;  // as BSplineBasis1D::evaluate
  const int span = std::min(nSpans - 1, std::max(0, static_cast<int>(std::floor(y0))));
  const Jet x = (u + 1.0) * B.ih - static_cast<double>(span);
  std::vector<Jet> prev(1, Jet::constant(1.0, u.order())), cur;
  for (int d = 1; d <= p; ++d) {
    cur.assign(d + 1, Jet::constant(0.0, u.order()));
    for (int a = 0; a <= d; ++a) {
      if (a >= 1) cur[a] = cur[a] + (x - static_cast<double>(a - d)) * prev[a - 1];
      if (a <= d - 1) cur[a] = cur[a] + (static_cast<double>(a + 1) - x) * prev[a];
      cur[a] = cur[a] / static_cast<double>(d);
    }
    prev.swap(cur);
  }
  N = prev;
  return span;
}

}  // namespace

std::vector<Eigen::Vector3d> chartDerivatives(const ManifoldSurface& S, const SurfacePoint& p, int corner,
                                              int order) {
  if (order < 0 || order > Jet::kMaxOrder) CARPUS_THROW_INPUT("derivative order must be in [0, 10], got ", order);
  const ChartAtlas& atlas = S.atlas();
  const int m = S.options().grid, deg = S.options().degree;
  const detail::BSplineBasis1D basis(deg, m);
  const CornerMap& cb = atlas.corner(p.quad, corner);
  const Complex w0 = atlas.toChart(p, corner);
  const ComplexJet omega = ComplexJet::variableZ(w0, order);
  // zeta = s + i t as a function of the base chart coordinate.
  ComplexJet zb = omega * std::conj(cb.rotation);
  if (cb.exponent != 1.0) zb = pow(zb, 1.0 / cb.exponent);
  const ComplexJet zeta = (zb - cb.beta) * (1.0 / cb.alpha);

  std::array<Jet, 3> num = {Jet::constant(0, order), Jet::constant(0, order), Jet::constant(0, order)};
  Jet den = Jet::constant(0, order);
  std::vector<Jet> Nu, Nv;
  for (int k = 0; k < 4; ++k) {
    const CornerMap& c = atlas.corner(p.quad, k);
    const Complex z0 = c.cornerCoordinate(p.s, p.t);
    if (absFast(z0) >= c.supportRadiusZ) continue;
    ComplexJet w;
    if (k == corner) {
      w = omega;
    } else {
      ComplexJet z = zeta * c.alpha + c.beta;
      if (c.exponent != 1.0) z = pow(z, c.exponent);
      w = z * c.rotation;
    }
    const Jet r = sqrt(w.re * w.re + w.im * w.im);
    const Jet b = blendJet(atlas.blend(), r);
    if (b.value() == 0.0 && r.value() >= atlas.blend().r1()) continue;
    const int iu = basisJet(basis, w.re, Nu);
    const int iv = basisJet(basis, w.im, Nv);
    const ControlPoints& G = S.controlPoints();
    const int base = c.vertex * m * m;
    for (int a = 0; a <= deg; ++a)
      for (int bb = 0; bb <= deg; ++bb) {
        const Jet nn = b * Nu[a] * Nv[bb];
        const auto g = G.row(base + (iu + a) * m + iv + bb);
        for (int d = 0; d < 3; ++d) num[d] = num[d] + g(d) * nn;
      }
    den = den + b;
  }
  std::vector<Eigen::Vector3d> out(Jet::size(order));
  for (int d = 0; d < 3; ++d) {
    const Jet q = num[d] / den;
    for (int tot = 0; tot <= order; ++tot)
      for (int j = 0; j <= tot; ++j) out[Jet::index(tot - j, j)][d] = q.derivative(tot - j, j);
  }
  return out;
}

ContinuityReport measureContinuity(const ManifoldSurface& S, int maxOrder, int samplesPerEdge) {
  if (samplesPerEdge < 1) CARPUS_THROW_INPUT("samples per edge must be >= 1");
  const PolyhedronTopology& M = S.topology().manifold;
  static const double P[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
  std::vector<double> maxJump(maxOrder + 1, 0.0), maxMag(maxOrder + 1, 0.0);
  ContinuityReport rep;
  for (int h = 0; h < M.nHalfedges(); ++h) {
    const int t = M.twin(h);
    if (t < 0 || t < h) continue;
    const int q1 = M.face(h), q2 = M.face(t);
    const int k1 = h - M.faceHalfedge(q1);            // origin(h) in q1
    const int k2 = (t - M.faceHalfedge(q2) + 1) % 4;  // origin(h) = target(t) in q2
    const int k1b = (k1 + 1) % 4;                     // target(h) in q1
    const int k2b = t - M.faceHalfedge(q2);           // target(h) = origin(t) in q2
    for (int i = 1; i <= samplesPerEdge; ++i) {
      const double f = static_cast<double>(i) / (samplesPerEdge + 1);
      const int n1 = (k1 + 1) % 4, o2 = (k2 + 3) % 4;
      const SurfacePoint p1{q1, P[k1][0] + f * (P[n1][0] - P[k1][0]), P[k1][1] + f * (P[n1][1] - P[k1][1])};
      const SurfacePoint p2{q2, P[k2][0] + f * (P[o2][0] - P[k2][0]), P[k2][1] + f * (P[o2][1] - P[k2][1])};
      // Compare in the chart of the nearer end vertex.
      const bool useOrigin = f <= 0.5;
      const auto a = chartDerivatives(S, p1, useOrigin ? k1 : k1b, maxOrder);
      const auto b = chartDerivatives(S, p2, useOrigin ? k2 : k2b, maxOrder);
      for (int tot = 0; tot <= maxOrder; ++tot)
        for (int j = 0; j <= tot; ++j) {
          const int idx = detail::Jet::index(tot - j, j);
          maxJump[tot] = std::max(maxJump[tot], (a[idx] - b[idx]).norm());
          maxMag[tot] = std::max(maxMag[tot], std::max(a[idx].norm(), b[idx].norm()));
        }
      ++rep.edgePoints;
    }
  }
  rep.jumps.resize(maxOrder + 1);
  for (int o = 0; o <= maxOrder; ++o) rep.jumps[o] = maxMag[o] > 0 ? maxJump[o] / maxMag[o] : maxJump[o];
  return rep;
}

double partitionOfUnityError(const ManifoldSurface& S, int samples, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> quad(0, S.nQuads() - 1);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  double worst = 0;
  for (int i = 0; i < samples; ++i) {
    const SurfacePoint p{quad(rng), u(rng), u(rng)};
    double w[4];
    S.atlas().partitionOfUnity(p, w);
    worst = std::max(worst, std::abs(w[0] + w[1] + w[2] + w[3] - 1.0));
  }
  return worst;
}

}  // namespace carpus
