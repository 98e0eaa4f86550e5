#include "carpus/surface/closest_point.h"

#include <embree3/rtcore.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <limits>
#include <mutex>
#include <numeric>
#include <string>
#include <utility>

#include "embree_device.h"
#include "evaluation_isa.h"

namespace carpus {

// ---------------------------------------------------------------------------------------------
// Closest point on a triangle (Voronoi regions of vertices, edges and face), double precision.

Eigen::Vector3d closestPointOnTriangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                       const Eigen::Vector3d& b, const Eigen::Vector3d& c,
                                       Eigen::Vector3d* bary) {
  auto out = [&](double u, double v, double w) {
    if (bary) *bary = Eigen::Vector3d(u, v, w);
    return Eigen::Vector3d(u * a + v * b + w * c);
  };
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return out(1, 0, 0);
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return out(0, 1, 0);
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double v = d1 / (d1 - d3);
    return out(1 - v, v, 0);
  }
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return out(0, 0, 1);
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double w = d2 / (d2 - d6);
    return out(1 - w, 0, w);
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return out(0, 1 - w, w);
  }
  const double denom = 1.0 / (va + vb + vc);
  const double v = vb * denom, w = vc * denom;
  return out(1 - v - w, v, w);
}

// ---------------------------------------------------------------------------------------------

namespace {

struct Candidate {
  unsigned triangle;
  double distance;
  Eigen::Vector3d bary;
};

// A cluster's triangles lie within the slab |n . (y - c)| <= halfThickness and the cylinder of
// `radius` about the axis through c along n (centred frame, rounded up), so every point y of them has
// |x - y|^2 >= (|p| - halfThickness)_+^2 + (rho - radius)_+^2, p and rho the axial and radial
// coordinates of x. pad: the largest padST of its triangles.
struct ClusterSlab {
  double c[3], n[3];
  double halfThickness, radius, pad;
  // Every triangle of the cluster lies farther than `limit` from x (with a relative margin for the
  // rounding of the bound: the exact distances decide near the limit).
  bool beyond(const Eigen::Vector3d& x, double limit) const {
    const double e0 = x[0] - c[0], e1 = x[1] - c[1], e2 = x[2] - c[2];
    const double p = e0 * n[0] + e1 * n[1] + e2 * n[2];
    const double rho = std::sqrt(std::max(0.0, e0 * e0 + e1 * e1 + e2 * e2 - p * p));
    const double a = std::max(0.0, std::abs(p) - halfThickness), b = std::max(0.0, rho - radius);
    return a * a + b * b > limit * limit * (1 + 1e-9);
  }
};

struct PointQueryState {
  Eigen::Vector3d x;  // centred query point (double)
  double best = std::numeric_limits<double>::infinity();  // nearest triangle distance so far
  int bestTriangle = -1;
  const double* triVerts = nullptr;  // centred tessellation vertices, 9 per triangle
  const double* spheres = nullptr;   // bounding sphere per triangle (centre, radius); with candidates only
  // Candidate collection (null: nearest triangle only). upper bounds the smooth distance d*:
  // min(initial bound, d_g + padTS[g]) over the triangles g seen; a triangle f can hold the smooth
  // foot only if d_f - padST[f] <= d* <= upper, and the culling radius is upper + padSTmax.
  std::vector<Candidate>* candidates = nullptr;
  const float* padST = nullptr;
  const float* padTS = nullptr;
  double padSTmax = 0;
  double upper = std::numeric_limits<double>::infinity();
  double floatPad = 0;  // float rounding of vertices and query point, mm
  double reach = std::numeric_limits<double>::infinity();  // the radius last set (before rounding up)
  // Cluster scene: the triangles of cluster c are clusterTriangles[clusterStart[c] .. clusterStart[c + 1]).
  const unsigned* clusterStart = nullptr;
  const unsigned* clusterTriangles = nullptr;
  const ClusterSlab* slabs = nullptr;  // with candidates: per cluster
  // The clusters' triangles in lanes (kClusterSoA doubles per cluster: corners, bounding spheres,
  // padST): set when the AVX2 build is in use, which then tests a cluster's triangles four at a time.
  const double* clusterSoA = nullptr;
};

float inflateRadius(double r, double absolute = 0) {
  if (!std::isfinite(r) || r > 1e30) return std::numeric_limits<float>::infinity();
  // Round up so that no triangle within r is culled by float comparisons (the float vertices and
  // query point are within `absolute` of the double ones).
  const double padded = r * (1.0 + 1e-5) + 1e-6 + absolute;
  float f = static_cast<float>(padded);
  return std::nextafter(f, std::numeric_limits<float>::infinity());
}

// Squared distance from p to triangle (a, b, c) and the barycentric coordinates of the closest point
// (the same Voronoi-region logic as closestPointOnTriangle, on raw arrays).
inline double pointTriangle2(const double* p, const double* a, const double* b, const double* c, double bary[3]) {
  const double ab0 = b[0] - a[0], ab1 = b[1] - a[1], ab2 = b[2] - a[2];
  const double ac0 = c[0] - a[0], ac1 = c[1] - a[1], ac2 = c[2] - a[2];
  const double ap0 = p[0] - a[0], ap1 = p[1] - a[1], ap2 = p[2] - a[2];
  auto set = [&](double u, double v, double w) {
    bary[0] = u;
    bary[1] = v;
    bary[2] = w;
    const double y0 = u * a[0] + v * b[0] + w * c[0] - p[0], y1 = u * a[1] + v * b[1] + w * c[1] - p[1],
                 y2 = u * a[2] + v * b[2] + w * c[2] - p[2];
    return y0 * y0 + y1 * y1 + y2 * y2;
  };
  const double d1 = ab0 * ap0 + ab1 * ap1 + ab2 * ap2, d2 = ac0 * ap0 + ac1 * ap1 + ac2 * ap2;
  if (d1 <= 0 && d2 <= 0) return set(1, 0, 0);
  const double bp0 = p[0] - b[0], bp1 = p[1] - b[1], bp2 = p[2] - b[2];
  const double d3 = ab0 * bp0 + ab1 * bp1 + ab2 * bp2, d4 = ac0 * bp0 + ac1 * bp1 + ac2 * bp2;
  if (d3 >= 0 && d4 <= d3) return set(0, 1, 0);
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double v = d1 / (d1 - d3);
    return set(1 - v, v, 0);
  }
  const double cp0 = p[0] - c[0], cp1 = p[1] - c[1], cp2 = p[2] - c[2];
  const double d5 = ab0 * cp0 + ab1 * cp1 + ab2 * cp2, d6 = ac0 * cp0 + ac1 * cp1 + ac2 * cp2;
  if (d6 >= 0 && d5 <= d6) return set(0, 0, 1);
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double w = d2 / (d2 - d6);
    return set(1 - w, 0, w);
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return set(0, 1 - w, w);
  }
  const double denom = 1.0 / (va + vb + vc);
  const double v = vb * denom, w = vc * denom;
  return set(1 - v - w, v, w);
}

// Bounding-sphere rejection: triangle f (sphere centre and radius in `spheres`) lies farther than
// `reach` from x.
inline bool beyondSphere(const double* spheres, unsigned f, const Eigen::Vector3d& x, double reach) {
  const double* b = spheres + 4 * static_cast<std::size_t>(f);
  const double e0 = x[0] - b[0], e1 = x[1] - b[1], e2 = x[2] - b[2];
  const double lim = reach + b[3];
  return e0 * e0 + e1 * e1 + e2 * e2 > lim * lim;
}

// Distance (squared) from x to triangle f of the centred vertex array (9 per triangle), with barycentrics.
inline double triangleDistance2(const double* triVerts, unsigned f, const Eigen::Vector3d& x, double bary[3]) {
  const double* t = triVerts + 9 * static_cast<std::size_t>(f);
  return pointTriangle2(x.data(), t, t + 3, t + 6, bary);
}
inline double triangleDistance(const double* triVerts, unsigned f, const Eigen::Vector3d& x, double bary[3]) {
  return std::sqrt(triangleDistance2(triVerts, f, x, bary));
}

// One triangle of a point query, its squared distance d2 and barycentrics computed; true if it shrank
// the query radius.
inline bool visitTriangleAt(PointQueryState* q, unsigned f, double d2, const double bary[3],
                            RTCPointQueryFunctionArguments* args) {
  // With candidates, a triangle certainly farther than upper + padST[f] is no candidate and cannot
  // lower upper (that needs d + padTS[f] < upper): it is dropped on the squared distance, without the
  // square root (the margin covers the rounding of both sides; the other triangles get the same tests
  // as before, so the candidates are the same).
  if (q->candidates) {
    const double T = q->upper + q->padST[f];
    if (d2 > T * T * (1 + 1e-12)) return false;
  }
  const double d = std::sqrt(d2);
  if (d < q->best) {
    q->best = d;
    q->bestTriangle = static_cast<int>(f);
  }
  double reach;
  if (q->candidates) {
    q->upper = std::min(q->upper, d + q->padTS[f]);
    if (d <= q->upper + q->padST[f]) q->candidates->push_back({f, d, Eigen::Vector3d(bary[0], bary[1], bary[2])});
    reach = q->upper + q->padSTmax;
  } else {
    reach = q->best;
  }
  if (!(reach < q->reach)) return false;
  q->reach = reach;
  const float r = inflateRadius(reach, q->floatPad);
  if (r < args->query->radius) {
    args->query->radius = r;
    return true;
  }
  return false;
}

// One triangle of a point query; true if it shrank the query radius.
inline bool visitTriangle(PointQueryState* q, unsigned f, RTCPointQueryFunctionArguments* args) {
  if (q->spheres && beyondSphere(q->spheres, f, q->x, q->reach)) return false;
  double bary[3];
  const double d2 = triangleDistance2(q->triVerts, f, q->x, bary);
  return visitTriangleAt(q, f, d2, bary, args);
}

// A cluster's triangles in lanes: kClusterLanes values per corner coordinate (ax, ay, az, bx, ..., cz),
// then per bounding-sphere coordinate (centre x, y, z, radius), then padST; lane k the cluster's k-th
// triangle (unused lanes repeat its last one).
constexpr int kClusterLanes = 8;
constexpr int kSphereArray = 9;  // the first of the bounding-sphere arrays (after the 9 corner coordinates)
constexpr int kPadArray = kSphereArray + 4;
constexpr int kClusterArrays = kPadArray + 1;
constexpr int kClusterSoA = kClusterArrays * kClusterLanes;

#if CARPUS_AVX2_DISPATCH
using V4d = double __attribute__((vector_size(32)));
using V4l = long long __attribute__((vector_size(32)));

[[gnu::target("avx2")]] inline V4d loadLanes(const double* a) {
  V4d v;
  __builtin_memcpy(&v, a, sizeof v);
  return v;
}

// pointTriangle2 for four triangles at once (AVX2 without FMA): each lane makes the scalar function's
// operations in its order and takes the Voronoi region the scalar one would (the first whose test
// holds, in the same order), so every lane's squared distance and barycentrics have its bits.
// soa: the first of the four lanes' ax (the other arrays kClusterLanes apart). Writes the squared
// distances to d2[0..4), the barycentrics to u, v, w [0..4), and to keep[0..4) whether the triangle
// passes visitTriangle's two rejection tests with the bounds `reach` and `upper`: its bounding sphere
// (beyondSphere) and its candidate test (d2 > (upper + padST)^2 (1 + 1e-12)), with their operations.
[[gnu::target("avx2")]] inline void pointTriangle2x4(const double* soa, const double p[3], double reach, double upper,
                                                     double* d2, double* bu, double* bv, double* bw, long long* keep) {
  const V4d a0 = loadLanes(soa), a1 = loadLanes(soa + kClusterLanes), a2 = loadLanes(soa + 2 * kClusterLanes),
            b0 = loadLanes(soa + 3 * kClusterLanes), b1 = loadLanes(soa + 4 * kClusterLanes),
            b2 = loadLanes(soa + 5 * kClusterLanes), c0 = loadLanes(soa + 6 * kClusterLanes),
            c1 = loadLanes(soa + 7 * kClusterLanes), c2 = loadLanes(soa + 8 * kClusterLanes);
  const V4d p0 = {p[0], p[0], p[0], p[0]}, p1 = {p[1], p[1], p[1], p[1]}, p2 = {p[2], p[2], p[2], p[2]};
  const V4d zero = {0, 0, 0, 0}, one = {1, 1, 1, 1};
  const V4d ab0 = b0 - a0, ab1 = b1 - a1, ab2 = b2 - a2;
  const V4d ac0 = c0 - a0, ac1 = c1 - a1, ac2 = c2 - a2;
  const V4d ap0 = p0 - a0, ap1 = p1 - a1, ap2 = p2 - a2;
  const V4d d1 = ab0 * ap0 + ab1 * ap1 + ab2 * ap2, dd2 = ac0 * ap0 + ac1 * ap1 + ac2 * ap2;
  const V4d bp0 = p0 - b0, bp1 = p1 - b1, bp2 = p2 - b2;
  const V4d d3 = ab0 * bp0 + ab1 * bp1 + ab2 * bp2, d4 = ac0 * bp0 + ac1 * bp1 + ac2 * bp2;
  const V4d vc = d1 * d4 - d3 * dd2;
  const V4d cp0 = p0 - c0, cp1 = p1 - c1, cp2 = p2 - c2;
  const V4d d5 = ab0 * cp0 + ab1 * cp1 + ab2 * cp2, d6 = ac0 * cp0 + ac1 * cp1 + ac2 * cp2;
  const V4d vb = d5 * dd2 - d1 * d6;
  const V4d va = d3 * d6 - d5 * d4;
  // The interior, then the regions from the scalar function's last test to its first, each replacing
  // the lanes where its test holds: the first test that holds decides, as there. (A macro: a lambda
  // would not be compiled for the function's AVX2 target.)
  const V4d denom = one / (va + vb + vc);
  V4d v = vb * denom, w = vc * denom;
  V4d u = one - v - w;
#define CARPUS_TAKE(m, uu, vv, ww) \
  do {                              \
    const V4l mask = (m);           \
    u = mask ? (uu) : u;            \
    v = mask ? (vv) : v;            \
    w = mask ? (ww) : w;            \
  } while (false)
  const V4d e43 = d4 - d3, e56 = d5 - d6;
  const V4d wBC = e43 / (e43 + e56);
  CARPUS_TAKE((va <= zero) & (e43 >= zero) & (e56 >= zero), zero, one - wBC, wBC);
  const V4d wAC = dd2 / (dd2 - d6);
  CARPUS_TAKE((vb <= zero) & (dd2 >= zero) & (d6 <= zero), one - wAC, zero, wAC);
  CARPUS_TAKE((d6 >= zero) & (d5 <= d6), zero, zero, one);
  const V4d vAB = d1 / (d1 - d3);
  CARPUS_TAKE((vc <= zero) & (d1 >= zero) & (d3 <= zero), one - vAB, vAB, zero);
  CARPUS_TAKE((d3 >= zero) & (d4 <= d3), zero, one, zero);
  CARPUS_TAKE((d1 <= zero) & (dd2 <= zero), one, zero, zero);
#undef CARPUS_TAKE
  const V4d y0 = u * a0 + v * b0 + w * c0 - p0, y1 = u * a1 + v * b1 + w * c1 - p1, y2 = u * a2 + v * b2 + w * c2 - p2;
  const V4d r = y0 * y0 + y1 * y1 + y2 * y2;
  const V4d e0 = p0 - loadLanes(soa + kSphereArray * kClusterLanes),
            e1 = p1 - loadLanes(soa + (kSphereArray + 1) * kClusterLanes),
            e2 = p2 - loadLanes(soa + (kSphereArray + 2) * kClusterLanes);
  const V4d reachV = {reach, reach, reach, reach}, upperV = {upper, upper, upper, upper};
  const V4d lim = reachV + loadLanes(soa + (kSphereArray + 3) * kClusterLanes);
  const V4d T = upperV + loadLanes(soa + kPadArray * kClusterLanes);
  const V4d margin = {1 + 1e-12, 1 + 1e-12, 1 + 1e-12, 1 + 1e-12};
  const V4l k = ~((e0 * e0 + e1 * e1 + e2 * e2 > lim * lim) | (r > T * T * margin));
  __builtin_memcpy(d2, &r, sizeof r);
  __builtin_memcpy(bu, &u, sizeof u);
  __builtin_memcpy(bv, &v, sizeof v);
  __builtin_memcpy(bw, &w, sizeof w);
  __builtin_memcpy(keep, &k, sizeof k);
}

// The cluster's triangle distances (AVX2, in lanes), then each triangle in order as visitTriangle
// takes it: the same tests against the state as it changes, the same candidates. A triangle that the
// rejection tests drop with the state at the cluster's start is dropped with any later one (reach and
// upper only shrink), so it is skipped at once.
[[gnu::target("avx2")]] bool visitClusterAvx2(PointQueryState* q, unsigned c, RTCPointQueryFunctionArguments* args) {
  const unsigned first = q->clusterStart[c], count = q->clusterStart[c + 1] - first;
  const double* soa = q->clusterSoA + static_cast<std::size_t>(kClusterSoA) * c;
  double d2[kClusterLanes], bary[3][kClusterLanes];
  long long keep[kClusterLanes];
  for (unsigned l = 0; l < count; l += 4)
    pointTriangle2x4(soa + l, q->x.data(), q->reach, q->upper, d2 + l, bary[0] + l, bary[1] + l, bary[2] + l, keep + l);
  bool shrank = false;
  for (unsigned k = 0; k < count; ++k) {
    if (!keep[k]) continue;
    const unsigned f = q->clusterTriangles[first + k];
    if (q->spheres && beyondSphere(q->spheres, f, q->x, q->reach)) continue;
    const double b[3] = {bary[0][k], bary[1][k], bary[2][k]};
    shrank = visitTriangleAt(q, f, d2[k], b, args) || shrank;
  }
  return shrank;
}
#endif

// Triangle scene: primitive = triangle.
bool pointQueryCallback(RTCPointQueryFunctionArguments* args) {
  return visitTriangle(static_cast<PointQueryState*>(args->userPtr), args->primID, args);
}

// Cluster scene: primitive = a cluster of triangles, tested in one loop.
bool clusterQueryCallback(RTCPointQueryFunctionArguments* args) {
  auto* q = static_cast<PointQueryState*>(args->userPtr);
  const unsigned c = args->primID;
  // With candidates, a cluster whose slab bound exceeds upper + pad holds no candidate and no triangle
  // that could lower `upper`: its triangles need no test (the answer is unchanged). Embree's box test
  // passes clusters that lie sideways of the foot: this rejects most of them.
  if (q->slabs && q->candidates && q->slabs[c].beyond(q->x, q->upper + q->slabs[c].pad)) return false;
#if CARPUS_AVX2_DISPATCH
  if (q->clusterSoA) return visitClusterAvx2(q, c, args);
#endif
  bool shrank = false;
  for (unsigned k = q->clusterStart[c]; k < q->clusterStart[c + 1]; ++k)
    shrank = visitTriangle(q, q->clusterTriangles[k], args) || shrank;
  return shrank;
}

// mayBeWithin: stops at the first triangle f with d_f - padST[f] <= limit (a smooth point of its
// region may lie within `limit` of x).
struct WithinState {
  Eigen::Vector3d x;
  const double* triVerts = nullptr;
  const double* spheres = nullptr;
  const float* padST = nullptr;
  double limit = 0;
  double reach = 0;  // limit + the largest padST
  bool found = false;
  const unsigned* clusterStart = nullptr;  // as in PointQueryState
  const unsigned* clusterTriangles = nullptr;
  const ClusterSlab* slabs = nullptr;
};

// Cluster scene: stops at the first triangle of the cluster within the limit.
bool withinCallback(RTCPointQueryFunctionArguments* args) {
  auto* q = static_cast<WithinState*>(args->userPtr);
  if (q->found) return false;
  const unsigned c = args->primID;
  if (q->slabs && q->slabs[c].beyond(q->x, q->limit + q->slabs[c].pad)) return false;
  for (unsigned k = q->clusterStart[c]; k < q->clusterStart[c + 1]; ++k) {
    const unsigned f = q->clusterTriangles[k];
    if (beyondSphere(q->spheres, f, q->x, q->reach)) continue;
    double bary[3];
    if (triangleDistance(q->triVerts, f, q->x, bary) - q->padST[f] > q->limit) continue;
    q->found = true;
    args->query->radius = 0;  // done: no further traversal needed
    return true;
  }
  return false;
}

struct Refined {
  SurfacePoint p;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();  // set when known from the last derivatives
  bool haveNormal = false;
  double distance2 = std::numeric_limits<double>::infinity();
  int iterations = 0;
  bool converged = false;
  // The surface's model at the foot (FootModel): chart, coordinate and jet, when the last step left one.
  int modelChart = -1;
  Complex modelW{0, 0};
  SurfaceJet modelJet;
};

// The foot a seed names (a bare foot, or a model's).
inline const SurfacePoint& footOf(const SurfacePoint& p) { return p; }
inline const SurfacePoint& footOf(const FootModel& m) { return m.foot; }

}  // namespace

constexpr int kMaxRegions = 256;
constexpr double kMergeParam = 2e-4;
// The same after the first step, wider: a Newton step of a positive definite model that lands within
// 2e-3 quad units (~0.01 mm on these bones' quads) of a converged foot has a start in that foot's
// quadratic basin (the next step would land within ~1e-5); a second minimum that close would need a
// bump of the cubic patches on a scale far below their knot spacing.
constexpr double kMergeParamFirstStep = 2e-3;
// A Newton step of a positive definite model shorter than this (chart units) is taken without the
// descent check (one position evaluation per try): on control 1's capitate, whose quads are ~1.4 mm,
// many first steps from a triangle's seed or a 0.05 mm warm move are 0.05-0.1 units long, and with the
// old 0.05 they paid for a position that the next evaluation gives anyway (twenty-ninth session,
// docs/benchmarks.md: 7-8% on cold and warm queries, the same iterations and accuracy).
constexpr double kSmallStep = 0.1;

struct SurfaceQuery::Impl {
  ManifoldSurface surface;
  SurfaceQueryOptions options;
  Tessellation tess;
  Eigen::Vector3d centre;
  std::vector<double> vertices;  // centred, interleaved
  std::vector<int> triangles;
  std::vector<std::array<double, 6>> triangleCoords;  // (s, t) of the three corners in the triangle's quad
  double scale = 1;          // bounding-box diagonal, mm
  double tessError = 0;      // padded tessellation error, mm
  double cellSize = 0;       // longest tessellation edge, mm
  // Per-triangle one-sided error bounds (the max over the triangle's quad, times errorSafety):
  // padST[f]: every smooth point of f's parameter region is within padST[f] of triangle f;
  // padTS[f]: every point of triangle f is within padTS[f] of the smooth surface.
  std::vector<double> triVerts;  // centred, 9 per triangle
  std::vector<double> spheres;   // bounding sphere per triangle: centroid, radius (rounded up)
  std::vector<float> padST, padTS;
  double padSTmax = 0;
  double floatPad = 0;
  std::vector<char> boundaryEdgeOfQuad;  // 4 per quad: edge k (corner k -> k+1) is on the boundary
  bool indexed = false;          // the tessellation and the cluster BVH were built (buildIndex)
  detail::EmbreeScene scene;     // the tessellation's triangles (ray casts, nearest triangle; rayIndex)
  // Point-query BVH over clusters of 2 x 2 tessellation cells of one quad (up to 8 triangles): Embree
  // calls back once per cluster, whose triangles are then tested in one loop (the same triangles
  // are tested, with a quarter of the callbacks).
  detail::EmbreeScene clusters;
  std::vector<unsigned> clusterStart, clusterTriangles;
  std::vector<ClusterSlab> slabs;
  std::vector<double> clusterSoA;  // the clusters' triangles in lanes (kClusterSoA per cluster; AVX2 CPUs)

  Impl(const ManifoldSurface& S, const SurfaceQueryOptions& o) : surface(S), options(o) {}

  bool onBoundary(const SurfacePoint& p) const {
    const char* e = &boundaryEdgeOfQuad[4 * static_cast<std::size_t>(p.quad)];
    return (e[0] && p.t == 0) || (e[1] && p.s == 1) || (e[2] && p.t == 1) || (e[3] && p.s == 0);
  }

  // Whether surface point p lies in the parameter triangle of tessellation triangle f (its quad).
  bool holds(unsigned f, const SurfacePoint& p) const {
    if (tess.triangleQuad[f] != p.quad) return false;
    const auto& c = triangleCoords[f];
    const double ax = c[0], ay = c[1], bx = c[2], by = c[3], cx = c[4], cy = c[5];
    const double d = (by - cy) * (ax - cx) + (cx - bx) * (ay - cy);
    const double l0 = ((by - cy) * (p.s - cx) + (cx - bx) * (p.t - cy)) / d;
    const double l1 = ((cy - ay) * (p.s - cx) + (ax - cx) * (p.t - cy)) / d;
    const double eps = 1e-12;
    return l0 >= -eps && l1 >= -eps && 1 - l0 - l1 >= -eps;
  }

  SurfacePoint seedFromTriangle(unsigned f, const Eigen::Vector3d& bary) const {
    const auto& c = triangleCoords[f];
    return SurfacePoint{tess.triangleQuad[f],
                        std::clamp(bary[0] * c[0] + bary[1] * c[2] + bary[2] * c[4], 0.0, 1.0),
                        std::clamp(bary[0] * c[1] + bary[1] * c[3] + bary[2] * c[5], 0.0, 1.0)};
  }

  // Damped Newton for min |S(p) - x|^2 in the chart of p's nearest corner, switching charts.
  // Each iteration costs one second-order evaluation; the position is re-evaluated only when the
  // step is large (to check descent), and the loop stops without another evaluation once the
  // predicted move |J step| is below the tolerance (the next correction is then of its square).
  // `seedModel`: the surface's model at p (FootModel, checked): the first iteration steps from it
  // without an evaluation, and stops in none of its convergence tests (the model is not this
  // query's evaluation), so the answer always comes from an exact evaluation.
  Refined refine(const Eigen::Vector3d& x, SurfacePoint p, const Refined* into = nullptr,
                 const FootModel* seedModel = nullptr) const {
    const ChartAtlas& atlas = surface.atlas();
    Refined out;
    const double stepTol = options.tolerance * scale;
    double trust = 0.5;  // chart units
    double f = std::numeric_limits<double>::infinity();
    bool havePosition = false;
    Eigen::Vector3d Sp;
    for (int it = 1; it <= options.maxIterations; ++it) {
      out.iterations = it;
      const bool fromModel = it == 1 && seedModel;
      int v;
      Complex w0;
      SurfaceJet J;
      if (fromModel) {
        v = seedModel->chart;
        w0 = Complex(seedModel->w[0], seedModel->w[1]);
        J.position = seedModel->position;
        J.du = seedModel->du;
        J.dv = seedModel->dv;
        J.duu = seedModel->duu;
        J.duv = seedModel->duv;
        J.dvv = seedModel->dvv;
      } else {
        const int kb = ManifoldSurface::nearestCorner(p);
        v = atlas.corner(p.quad, kb).vertex;
        w0 = atlas.toChart(p, kb);
        J = surface.evaluateInChart(p, kb, 2);
      }
      // The model at the current iterate, should the loop stop here (chart v, coordinate w, jet).
      auto keepModel = [&](Complex w, const SurfaceJet& jet) {
        out.modelChart = v;
        out.modelW = w;
        out.modelJet = jet;
      };
      Sp = J.position;
      havePosition = true;
      const Eigen::Vector3d r = J.position - x;
      f = r.squaredNorm();
      const double onSurface = 1e-15 * scale;
      if (f <= onSurface * onSurface) {  // on the surface: |r| <= 1e-15 of the size (squared)
        if (fromModel) continue;  // evaluate at p
        out.converged = true;
        keepModel(w0, J);
        break;
      }
      const Eigen::Vector2d g(J.du.dot(r), J.dv.dot(r));
      // r normal to the surface: the cosines of its angles with S_u and S_v below 1e-14 (squared: no
      // square root or division on this chain).
      const double eu = J.du.squaredNorm(), ev = J.dv.squaredNorm();
      if (g[0] * g[0] < 1e-28 * eu * f && g[1] * g[1] < 1e-28 * ev * f) {
        if (fromModel) continue;  // evaluate at p
        out.converged = true;
        out.normal = J.du.cross(J.dv);
        out.haveNormal = true;
        keepModel(w0, J);
        break;
      }
      Eigen::Matrix2d H;
      H << J.du.dot(J.du) + J.duu.dot(r), J.du.dot(J.dv) + J.duv.dot(r), J.du.dot(J.dv) + J.duv.dot(r),
          J.dv.dot(J.dv) + J.dvv.dot(r);
      Eigen::Vector2d step;
      const bool positive = H.determinant() > 0 && H(0, 0) > 0;
      bool alongBoundary = false;
      if (positive) {
        step = -H.inverse() * g;
      } else {
        // H not positive definite. Far from a foot (H strongly indefinite), Gauss-Newton: the step of
        // the metric J^T J, which walks towards the foot like a projection. Where H is only mildly
        // indefinite (lambda_min(H) > -lambda_min(J^T J) / 2: x near a focal point of the surface, the
        // distance nearly flat along one direction), Gauss-Newton ignores the curvature term and
        // crawls (steps g / |S_u|^2 instead of g / ~0: a point 1.47 mm off a capitate's concave region
        // took 40 iterations without converging); there Newton on H + mu I instead, shifted to be
        // positive definite, mu = -lambda_min(H) + 0.01 tr(J^T J) (9 iterations for that point).
        // The smaller eigenvalue of the symmetric [[a, b], [b, c]].
        auto minEigenvalue = [](double a, double b, double c) { return 0.5 * (a + c) - std::hypot(0.5 * (a - c), b); };
        const double a = H(0, 0), b = H(0, 1), c = H(1, 1);
        const double ea = J.du.dot(J.du), eb = J.du.dot(J.dv), ec = J.dv.dot(J.dv);
        const double lmin = minEigenvalue(a, b, c), gmin = minEigenvalue(ea, eb, ec);
        if (lmin > -0.5 * gmin) {
          const double mu = -lmin + 0.01 * (ea + ec);
          const double a2 = a + mu, c2 = c + mu, det = a2 * c2 - b * b;
          step = -Eigen::Vector2d(c2 * g[0] - b * g[1], a2 * g[1] - b * g[0]) / det;
        } else {
          Eigen::Matrix2d JtJ;
          JtJ << ea, eb, eb, ec;
          step = -JtJ.ldlt().solve(g);
        }
      }
      // On the open boundary (the real axis of a boundary chart) with the step pointing out of the
      // surface: Newton along the boundary curve only.
      if (atlas.chart(v).boundary && std::abs(w0.imag()) <= 1e-14 && w0.imag() + step[1] < 0) {
        const double huu = H(0, 0) > 0 ? H(0, 0) : J.du.dot(J.du);
        step = Eigen::Vector2d(-g[0] / huu, 0.0);
        alongBoundary = true;
      }
      if (!step.allFinite()) break;
      // The tests below compare squares, so that no branch waits for a square root.
      double len2 = step.squaredNorm(), len = std::sqrt(len2);
      if (len2 > trust * trust) {
        step *= trust / len;
        len = trust;
        len2 = trust * trust;
      }
      const double predicted2 = (J.du * step[0] + J.dv * step[1]).squaredNorm();
      const double stopMove = 1e6 * stepTol;  // the largest predicted move |J step| after which to stop
      auto moveTo = [&](const Eigen::Vector2d& st) {
        Complex wn = w0 + Complex(st[0], st[1]);
        const double an = absFast(wn);
        if (an > 0.97) wn *= 0.97 / an;
        return atlas.fromChart(v, wn);
      };
      // Merging into an already refined region `into`: when the first Newton step of a positive
      // definite model lands within kMergeParamFirstStep of its converged foot, or the second within
      // kMergeParam (quad units, well under 1e-3 mm), this start is in that basin and would end
      // there: `into` is returned without the remaining iterations.
      if (into && positive && !alongBoundary && it <= 2) {
        const SurfacePoint pn = moveTo(step);
        const double merge = it == 1 ? kMergeParamFirstStep : kMergeParam;
        if (pn.quad == into->p.quad && std::abs(pn.s - into->p.s) < merge && std::abs(pn.t - into->p.t) < merge)
          return *into;
      }
      if (positive && !alongBoundary && len2 < kSmallStep * kSmallStep) {
        // A small step of a positive definite model: Newton on the local quadratic model
        // S~(d) = S + S_u d_u + S_v d_v + (S_uu d_u^2 + 2 S_uv d_u d_v + S_vv d_v^2) / 2 of the surface
        // (the derivatives at hand, no evaluation), so that the step errs by O(|d|^3) instead of the
        // O(|d|^2) of the Newton step on |S - x|^2.
        Eigen::Vector2d d = step;
        Eigen::Vector3d Sd, Du, Dv;
        auto model = [&](const Eigen::Vector2d& e) {
          Du = J.du + J.duu * e[0] + J.duv * e[1];
          Dv = J.dv + J.duv * e[0] + J.dvv * e[1];
          Sd = J.position + J.du * e[0] + J.dv * e[1] +
               0.5 * (J.duu * (e[0] * e[0]) + 2.0 * J.duv * (e[0] * e[1]) + J.dvv * (e[1] * e[1]));
        };
        // One Newton correction on the model: the plain step misses the model's minimiser by O(|d|^2),
        // the corrected one by O(|d|^4), below the model's own O(|d|^3) error. (A second correction,
        // taken until the twenty-eighth session, changed no query's iteration count on the benchmark
        // and cost ~9% of a warm query: docs/benchmarks.md.)
        model(d);
        const Eigen::Vector3d rt = Sd - x;
        const Eigen::Vector2d gt(Du.dot(rt), Dv.dot(rt));
        const double h00 = Du.dot(Du) + J.duu.dot(rt), h01 = Du.dot(Dv) + J.duv.dot(rt), h11 = Dv.dot(Dv) + J.dvv.dot(rt);
        const double det = h00 * h11 - h01 * h01;
        if (det > 0 && h00 > 0) {
          const Eigen::Vector2d dn = d - Eigen::Vector2d(h11 * gt[0] - h01 * gt[1], h00 * gt[1] - h01 * gt[0]) / det;
          // A model step far from Newton's is dropped for Newton's. (Squared: no square root on this chain.)
          const double half = 0.5 * len + 1e-300;
          if (dn.allFinite() && (dn - step).squaredNorm() <= half * half) d = dn;
        }
        step = d;
        // The foot error left after this step is ~ |S'''| |step|^3: stop after a predicted move of 1e-6 of the
        // surface size at the default tolerance (at least as accurate as the quadratic stop below, one
        // evaluation earlier).
        if (predicted2 <= stopMove * stopMove && !fromModel) {
          const Complex wn = w0 + Complex(step[0], step[1]);
          p = moveTo(step);
          out.converged = true;
          model(step);
          out.normal = Du.cross(Dv);
          out.haveNormal = true;
          // Position from the model (error ~ |S'''| |step|^3 / 6, below 1e-12 of the size) unless
          // moveTo clamped the step.
          if (absFast(wn) <= 0.97 && (!atlas.chart(v).boundary || wn.imag() >= 0)) {
            Sp = Sd;
            f = (Sd - x).squaredNorm();
            havePosition = true;
            // The model at the foot: the quadratic model's position and tangents there, and the
            // second derivatives of the evaluation (errors ~|S'''| |step|, a start for the next query).
            SurfaceJet at = J;
            at.position = Sd;
            at.du = Du;
            at.dv = Dv;
            keepModel(wn, at);
          } else {
            havePosition = false;
          }
          break;
        }
        p = moveTo(step);
        havePosition = false;
        trust = std::min(0.5, std::max(trust, 2 * len));
        continue;
      }
      // The foot error left after this step is ~ curvature * predicted^2, and the distance error is
      // second order in the foot error: stop after a step of 1e-6 of the surface size.
      if (predicted2 <= stopMove * stopMove && len < trust && !fromModel) {
        // Quadratic convergence: take the step and stop; the final position is evaluated below. The
        // tangents at the new point, to first order in the (tiny) step in this chart, give the normal
        // with an error of the order of the step squared.
        p = moveTo(step);
        havePosition = false;
        out.converged = true;
        const Eigen::Vector3d du = J.du + J.duu * step[0] + J.duv * step[1];
        const Eigen::Vector3d dv = J.dv + J.duv * step[0] + J.dvv * step[1];
        out.normal = du.cross(dv);
        out.haveNormal = true;
        break;
      }
      // Backtracking on |S - x|^2 (small Newton steps of a positive definite model are taken as they are).
      bool accepted = false;
      SurfacePoint pn;
      Eigen::Vector3d Sn;
      if (len2 < kSmallStep * kSmallStep && positive) {
        p = moveTo(step);
        havePosition = false;
        trust = std::min(0.5, std::max(trust, 2 * len));
        continue;
      }
      for (int bt = 0; bt < 30; ++bt) {
        pn = moveTo(step);
        Sn = surface.position(pn);
        const double fn = (Sn - x).squaredNorm();
        if (fn <= f * (1 + 1e-15) + 1e-300) {
          accepted = true;
          break;
        }
        step *= 0.5;
      }
      if (!accepted) {  // no descent possible along the step: at a (constrained) minimum
        out.converged = true;
        break;
      }
      const double moved = (Sn - Sp).norm();
      p = pn;
      Sp = Sn;
      f = (Sn - x).squaredNorm();
      if (moved <= stepTol) {
        out.converged = true;
        break;
      }
      trust = std::min(0.5, std::max(trust, 2 * len));
    }
    if (!havePosition) {
      Sp = surface.position(p);
      f = (Sp - x).squaredNorm();
    }
    out.p = p;
    out.position = Sp;
    out.distance2 = f;
    return out;
  }

  // The seed's region refined from a checked seed (checkSeedModel), from its model when it has one.
  Refined refineFrom(const Eigen::Vector3d& x, const FootModel& seed) const {
    return refine(x, seed.foot, nullptr, seed.hasModel() ? &seed : nullptr);
  }
  Refined refineFrom(const Eigen::Vector3d& x, const SurfacePoint& seed) const { return refine(x, seed); }

  // Local refinement from a checked seed (refineFrom); the answer's model into `model` when non-null.
  ClosestPoint fromSeed(const Eigen::Vector3d& x, const FootModel& seed, FootModel* model) const {
    const Refined r = refineFrom(x, seed);
    writeModel(r, model);
    return finish(x, r, 1);
  }

  // The certified global search after the seed's region was refined (`warm`), with the cut-off.
  std::optional<ClosestPoint> seeded(const SurfaceQuery& self, const Eigen::Vector3d& x, const Refined& warm,
                                     double maxDistance, FootModel* model) const;
  // A row of a certified seeded batch (its seed checked): from the seed when it names a foot, the cold
  // search otherwise; no cut-off.
  template <typename Seed>  // SurfacePoint or FootModel
  ClosestPoint seededRow(const SurfaceQuery& self, const Eigen::Vector3d& x, const Seed& seed, FootModel* model) const;

  // The FootModel of a refined foot (chart -1 when its last step left no model).
  static void writeModel(const Refined& r, FootModel* m) {
    if (!m) return;
    m->foot = r.p;
    m->chart = r.converged ? r.modelChart : -1;
    m->w = Eigen::Vector2d(r.modelW.real(), r.modelW.imag());
    m->position = r.modelJet.position;
    m->du = r.modelJet.du;
    m->dv = r.modelJet.dv;
    m->duu = r.modelJet.duu;
    m->duv = r.modelJet.duv;
    m->dvv = r.modelJet.dvv;
  }

  ClosestPoint finish(const Eigen::Vector3d& x, const Refined& r, int candidates) const {
    ClosestPoint cp;
    cp.foot = r.p;
    cp.position = r.position;
    const double nn = r.haveNormal ? r.normal.norm() : 0.0;
    cp.normal = nn > 0 ? Eigen::Vector3d(r.normal / nn) : surface.normal(r.p);
    cp.distance = std::sqrt(r.distance2);
    const double side = (x - r.position).dot(cp.normal);
    cp.signedDistance = side < 0 ? -cp.distance : cp.distance;
    cp.iterations = r.iterations;
    cp.candidates = candidates;
    cp.onBoundary = onBoundary(r.p);
    cp.status = r.converged ? Status::Success : Status::NoConvergence;
    return cp;
  }

  // Global query; `upper` bounds the smooth distance from above (inf if unknown), e.g. the distance
  // to the previous query's foot point.
  // `warm`: a region already refined (e.g. from a neighbouring query's foot): its distance bounds
  // d* from above (upper <= its distance), it is the best so far, and candidates whose tessellation
  // foot lies near its foot are not refined again. The answer is the same global one as without it.
  ClosestPoint query(const Eigen::Vector3d& x, double upper, std::vector<Candidate>& cands,
                     const Refined* warm = nullptr, FootModel* model = nullptr) const {
    PointQueryState st;
    st.x = x - centre;
    st.triVerts = triVerts.data();
    st.spheres = spheres.data();
    st.padST = padST.data();
    st.padTS = padTS.data();
    st.padSTmax = padSTmax;
    st.floatPad = floatPad;
    st.upper = upper;
    cands.clear();
    st.candidates = &cands;
    st.reach = upper + padSTmax;
    st.clusterStart = clusterStart.data();
    st.clusterTriangles = clusterTriangles.data();
    st.slabs = slabs.data();
    if (!clusterSoA.empty() && detail::avx2EvaluationInUse()) st.clusterSoA = clusterSoA.data();
    clusters.pointQuery(st.x.data(), inflateRadius(st.reach, floatPad), clusterQueryCallback, &st);
    if (cands.empty()) {  // radius too small (should not happen): unbounded retry
      st.best = st.upper = st.reach = std::numeric_limits<double>::infinity();
      clusters.pointQuery(st.x.data(), std::numeric_limits<float>::infinity(), clusterQueryCallback, &st);
    }
    // A triangle can hold the smooth foot only if d_f - padST[f] <= d* <= upper.
    const double limit = st.upper;
    cands.erase(std::remove_if(cands.begin(), cands.end(),
                               [&](const Candidate& c) { return c.distance > limit + padST[c.triangle]; }),
                cands.end());
    std::sort(cands.begin(), cands.end(), [](const Candidate& a, const Candidate& b) {
      return a.distance < b.distance || (a.distance == b.distance && a.triangle < b.triangle);
    });
    // Refine distinct regions in order of triangle distance: skip candidates whose tessellation foot
    // is near an already refined candidate's foot or result, and candidates that cannot beat the best
    // refined distance (d_f - padST[f] >= best).
    Refined best;
    double bestDistance = std::numeric_limits<double>::infinity();
    Eigen::Vector3d done[2 * kMaxRegions];
    int nDone = 0;
    const double merge2 = 4.0 * cellSize * cellSize;
    int refined = 0;
    int nearChecks = 0;
    constexpr int kMaxNearChecks = 4;
    // The warm region is the best so far (a tight bound: candidates that cannot beat it are not
    // refined). It stands only for the candidate whose parameter triangle holds the warm foot (below);
    // the other candidates that could be closer are refined exactly as in the cold search, so the
    // answer is the cold one, or the warm one when that is closer.
    bool warmPlaced = false;
    // A warm refinement that did not converge is no foot: its distance still bounds d* (`upper`), but
    // it neither stands for a candidate nor is a basin to merge into (its triangle's candidate would
    // be skipped, and the answer would be that unconverged point).
    if (warm && !warm->converged) warm = nullptr;
    if (warm) {
      best = *warm;
      bestDistance = std::sqrt(warm->distance2);
    }
    for (const Candidate& c : cands) {
      if (c.distance - padST[c.triangle] >= bestDistance) continue;
      const double* t = &triVerts[9 * static_cast<std::size_t>(c.triangle)];
      const Eigen::Vector3d y = c.bary[0] * Eigen::Map<const Eigen::Vector3d>(t) +
                                c.bary[1] * Eigen::Map<const Eigen::Vector3d>(t + 3) +
                                c.bary[2] * Eigen::Map<const Eigen::Vector3d>(t + 6) + centre;
      bool near = false;
      for (int k = 0; k < nDone; ++k)
        if ((done[k] - y).squaredNorm() < merge2) {
          near = true;
          break;
        }
      // A near candidate usually lies in the basin of a region already refined, but where the
      // distance is nearly flat two minima can lie within the merge radius (seen on 32 of 46k
      // joint-space samples, up to 0.024 mm): up to kMaxNearChecks near candidates whose triangle is
      // closer than the best smooth answer are refined as regions of their own.
      if (near && !options.exact) {
        if (nearChecks >= kMaxNearChecks || !(c.distance < bestDistance)) continue;
        ++nearChecks;
      }
      // The warm foot stands for the candidate to refine whose parameter triangle contains it:
      // Newton from that triangle's seed would start in the same triangle as the converged warm foot
      // (a fraction of a cell away) and end there (on the joint-space wrist benchmark: 65% of seeded
      // queries, 1.05 -> 0.40 refinements per query; the same answers). Later candidates are merged
      // with it or refined exactly as after any refined candidate.
      if (warm && !warmPlaced && holds(c.triangle, warm->p)) {
        warmPlaced = true;
        ++refined;
        done[nDone++] = y;
        done[nDone++] = warm->position;
        continue;
      }
      // Starts that fall into the best region so far end there without the remaining iterations.
      const Refined r = refine(x, seedFromTriangle(c.triangle, c.bary), std::isfinite(best.distance2) ? &best : nullptr);
      ++refined;
      done[nDone++] = y;
      done[nDone++] = r.position;
      if (r.distance2 < best.distance2) {
        best = r;
        bestDistance = std::sqrt(r.distance2);
      }
      if (refined >= kMaxRegions) break;
    }
    writeModel(best, model);
    return finish(x, best, refined);
  }
};

SurfaceQuery::SurfaceQuery(const ManifoldSurface& surface, const SurfaceQueryOptions& options)
    : impl_(std::make_unique<Impl>(surface, options)) {
  if (options.resolution < 1) CARPUS_THROW_INPUT("surface query resolution must be >= 1, got ", options.resolution);
  if (options.maxIterations < 1) CARPUS_THROW_INPUT("surface query maxIterations must be >= 1");
  Impl& I = *impl_;
  {
    const Eigen::MatrixX3d& Vm = surface.manifoldPositions();
    I.scale = std::max((Vm.colwise().maxCoeff() - Vm.colwise().minCoeff()).norm(), 1e-300);
    const PolyhedronTopology& M = surface.topology().manifold;
    I.boundaryEdgeOfQuad.assign(4 * static_cast<std::size_t>(M.nFaces()), 0);
    for (int q = 0; q < M.nFaces(); ++q)
      for (int k = 0; k < 4; ++k) I.boundaryEdgeOfQuad[4 * q + k] = M.twin(M.faceHalfedge(q) + k) < 0;
  }
  if (!options.buildIndex) return;
  I.tess = tessellate(surface, options.resolution);
  const Eigen::MatrixX3d& V = I.tess.mesh.vertices;
  const Eigen::Vector3d lo = V.colwise().minCoeff(), hi = V.colwise().maxCoeff();
  I.centre = 0.5 * (lo + hi);
  I.scale = std::max((hi - lo).norm(), 1e-300);
  I.vertices.resize(3 * static_cast<std::size_t>(V.rows()));
  for (Eigen::Index i = 0; i < V.rows(); ++i)
    for (int c = 0; c < 3; ++c) I.vertices[3 * i + c] = V(i, c) - I.centre[c];
  const int nT = I.tess.mesh.nFaces();
  I.triangles.resize(3 * static_cast<std::size_t>(nT));
  for (int f = 0; f < nT; ++f)
    for (int c = 0; c < 3; ++c) I.triangles[3 * f + c] = I.tess.mesh.faces[f][c];

  // (s, t) of triangle corners inside the triangle's quad: the sites may be tagged with a
  // neighbouring quad, so recover the grid position from the tessellation layout.
  const int N = options.resolution;
  I.triangleCoords.resize(nT);
  {
    int f = 0;
    for (int q = 0; q < surface.nQuads(); ++q)
      for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) {
          const double s0 = double(i) / N, s1 = double(i + 1) / N, t0 = double(j) / N, t1 = double(j + 1) / N;
          if ((i + j) % 2 == 0) {
            I.triangleCoords[f++] = {s0, t0, s1, t0, s1, t1};
            I.triangleCoords[f++] = {s0, t0, s1, t1, s0, t1};
          } else {
            I.triangleCoords[f++] = {s0, t0, s1, t0, s0, t1};
            I.triangleCoords[f++] = {s1, t0, s1, t1, s0, t1};
          }
        }
    CARPUS_ASSERT(f == nT, "tessellation layout changed");
  }
  // Tessellation error, sampled at 7 points inside every triangle: the parametric |S(s, t) - T(s, t)|
  // (its max times the safety factor is tessellationError()), and the two one-sided bounds the
  // candidate culling uses, each an upper bound at the sample: dist(S(s, t), triangle f) and
  // dist(T(s, t), S) <= |T(s, t) - S(s, t)| (the parametric error itself, so that bound is errs).
  // Quad by quad: a quad's triangles share their inner edges, so an edge midpoint's S is evaluated
  // once per quad (kept by its (s, t) on the half-step grid; both triangles compute the same (s, t)
  // bits, 0.5 a + 0.5 b of the edge's ends): 7 -> 5.75 evaluations per triangle at resolution 4.
  std::vector<double> errs(nT, 0.0), errST(nT, 0.0);
  const int trianglesPerQuad = 2 * N * N, half = 2 * N + 1;
  tbb::parallel_for(0, surface.nQuads(), [&](int q) {
    thread_local std::vector<Eigen::Vector3d> midS;
    thread_local std::vector<char> midDone;
    midS.resize(static_cast<std::size_t>(half) * half);
    midDone.assign(static_cast<std::size_t>(half) * half, 0);
    static const double B[7][3] = {{1 / 3., 1 / 3., 1 / 3.}, {.5, .5, 0}, {0, .5, .5}, {.5, 0, .5},
                                   {2 / 3., 1 / 6., 1 / 6.}, {1 / 6., 2 / 3., 1 / 6.}, {1 / 6., 1 / 6., 2 / 3.}};
    for (int f = q * trianglesPerQuad; f < (q + 1) * trianglesPerQuad; ++f) {
      const auto& c = I.triangleCoords[f];
      const int* t = &I.triangles[3 * static_cast<std::size_t>(f)];
      const int quad = I.tess.triangleQuad[f];
      double e = 0, eST = 0;
      const Eigen::Map<const Eigen::Vector3d> va(&I.vertices[3 * t[0]]), vb(&I.vertices[3 * t[1]]),
          vc(&I.vertices[3 * t[2]]);
      for (int k = 0; k < 7; ++k) {
        const double* b = B[k];
        const SurfacePoint p{quad, b[0] * c[0] + b[1] * c[2] + b[2] * c[4], b[0] * c[1] + b[1] * c[3] + b[2] * c[5]};
        const Eigen::Vector3d y = b[0] * va + b[1] * vb + b[2] * vc;  // T(s, t), centred
        Eigen::Vector3d Sp;
        if (k >= 1 && k <= 3 && quad == q) {  // an edge midpoint
          const std::size_t key = static_cast<std::size_t>(std::lround(p.s * 2 * N)) * half +
                                  static_cast<std::size_t>(std::lround(p.t * 2 * N));
          if (!midDone[key]) {
            midS[key] = surface.position(p) - I.centre;
            midDone[key] = 1;
          }
          Sp = midS[key];
        } else {
          Sp = surface.position(p) - I.centre;
        }
        const double param = (Sp - y).norm();
        e = std::max(e, param);
        eST = std::max(eST, (closestPointOnTriangle(Sp, va, vb, vc) - Sp).norm());
      }
      errs[f] = e;
      errST[f] = eST;
    }
  });
  I.tessError = options.errorSafety * (*std::max_element(errs.begin(), errs.end())) + 1e-9 * I.scale;
  {
    // Per quad: the max over the quad's triangles, times the safety factor.
    std::vector<double> qST(surface.nQuads(), 0.0), qTS(surface.nQuads(), 0.0);
    for (int f = 0; f < nT; ++f) {
      const int quad = I.tess.triangleQuad[f];
      qST[quad] = std::max(qST[quad], errST[f]);
      qTS[quad] = std::max(qTS[quad], errs[f]);  // dist(T(s, t), S) <= |T - S|: the parametric error
    }
    I.padST.resize(nT);
    I.padTS.resize(nT);
    I.padSTmax = 0;
    for (int f = 0; f < nT; ++f) {
      const int quad = I.tess.triangleQuad[f];
      // Rounded up to float.
      const double st = options.errorSafety * qST[quad] + 1e-9 * I.scale;
      const double ts = options.errorSafety * qTS[quad] + 1e-9 * I.scale;
      I.padST[f] = std::nextafter(static_cast<float>(st), std::numeric_limits<float>::infinity());
      I.padTS[f] = std::nextafter(static_cast<float>(ts), std::numeric_limits<float>::infinity());
      I.padSTmax = std::max(I.padSTmax, static_cast<double>(I.padST[f]));
    }
    I.triVerts.resize(9 * static_cast<std::size_t>(nT));
    for (int f = 0; f < nT; ++f)
      for (int k = 0; k < 3; ++k)
        for (int d = 0; d < 3; ++d) I.triVerts[9 * f + 3 * k + d] = I.vertices[3 * I.triangles[3 * f + k] + d];
    I.spheres.resize(4 * static_cast<std::size_t>(nT));
    for (int f = 0; f < nT; ++f) {
      const Eigen::Map<const Eigen::Vector3d> a(&I.triVerts[9 * f]), b(&I.triVerts[9 * f + 3]), c(&I.triVerts[9 * f + 6]);
      const Eigen::Vector3d m = (a + b + c) / 3.0;
      const double rad = std::max({(a - m).norm(), (b - m).norm(), (c - m).norm()});
      for (int d = 0; d < 3; ++d) I.spheres[4 * f + d] = m[d];
      I.spheres[4 * f + 3] = rad * (1 + 1e-12) + 1e-12 * I.scale;
    }
    double extent = 0;
    for (double v : I.vertices) extent = std::max(extent, std::abs(v));
    I.floatPad = 1e-6 * extent + 1e-9 * I.scale;
  }
  double cell = 0;
  for (int f = 0; f < nT; ++f)
    for (int k = 0; k < 3; ++k) {
      const Eigen::Map<const Eigen::Vector3d> a(&I.vertices[3 * I.triangles[3 * f + k]]),
          b(&I.vertices[3 * I.triangles[3 * f + (k + 1) % 3]]);
      cell = std::max(cell, (a - b).norm());
    }
  I.cellSize = cell;

  std::vector<float> fv(I.vertices.begin(), I.vertices.end());
  std::vector<unsigned> ti(I.triangles.begin(), I.triangles.end());
  if (options.rayIndex) I.scene = detail::EmbreeScene::triangles(fv, ti);
  {
    // Clusters: cells [2a, 2a + 2) x [2b, 2b + 2) of each quad's N x N grid (triangle 2 (q N^2 + i N + j) + k,
    // the layout above), boxed by their float vertices (the triangle scene's own rounding).
    constexpr int kCell = 2;
    const int nb = (N + kCell - 1) / kCell;
    std::vector<float> bounds;
    bounds.reserve(6 * static_cast<std::size_t>(surface.nQuads()) * nb * nb);
    I.clusterStart.clear();
    I.clusterTriangles.clear();
    I.clusterTriangles.reserve(static_cast<std::size_t>(nT));
    for (int q = 0; q < surface.nQuads(); ++q)
      for (int a = 0; a < nb; ++a)
        for (int b = 0; b < nb; ++b) {
          I.clusterStart.push_back(static_cast<unsigned>(I.clusterTriangles.size()));
          float blo[3] = {std::numeric_limits<float>::infinity(), std::numeric_limits<float>::infinity(),
                          std::numeric_limits<float>::infinity()};
          float bhi[3] = {-blo[0], -blo[1], -blo[2]};
          for (int i = kCell * a; i < std::min(N, kCell * (a + 1)); ++i)
            for (int j = kCell * b; j < std::min(N, kCell * (b + 1)); ++j)
              for (int k = 0; k < 2; ++k) {
                const unsigned f = static_cast<unsigned>(2 * ((static_cast<std::size_t>(q) * N + i) * N + j) + k);
                I.clusterTriangles.push_back(f);
                for (int c = 0; c < 3; ++c)
                  for (int d = 0; d < 3; ++d) {
                    const float v = fv[3 * static_cast<std::size_t>(ti[3 * static_cast<std::size_t>(f) + c]) + d];
                    blo[d] = std::min(blo[d], v);
                    bhi[d] = std::max(bhi[d], v);
                  }
              }
          bounds.insert(bounds.end(), {blo[0], blo[1], blo[2], bhi[0], bhi[1], bhi[2]});
        }
    I.clusterStart.push_back(static_cast<unsigned>(I.clusterTriangles.size()));
    CARPUS_ASSERT(I.clusterTriangles.size() == static_cast<std::size_t>(nT), "cluster layout changed");
    I.clusters = detail::EmbreeScene::boxes(std::move(bounds));
    // Slabs of the clusters, from the double (centred) triangle corners.
    const std::size_t nC = I.clusterStart.size() - 1;
    I.slabs.assign(nC, ClusterSlab{});
    for (std::size_t cl = 0; cl < nC; ++cl) {
      Eigen::Vector3d centre = Eigen::Vector3d::Zero(), normal = Eigen::Vector3d::Zero();
      int corners = 0;
      double pad = 0;
      for (unsigned k = I.clusterStart[cl]; k < I.clusterStart[cl + 1]; ++k) {
        const unsigned f = I.clusterTriangles[k];
        const Eigen::Map<const Eigen::Vector3d> a(&I.triVerts[9 * static_cast<std::size_t>(f)]),
            b(&I.triVerts[9 * static_cast<std::size_t>(f) + 3]), c(&I.triVerts[9 * static_cast<std::size_t>(f) + 6]);
        centre += a + b + c;
        corners += 3;
        normal += (b - a).cross(c - a);
        pad = std::max(pad, static_cast<double>(I.padST[f]));
      }
      centre /= std::max(corners, 1);
      const double nn = normal.norm();
      // A degenerate cluster (no normal): an axis of zero length makes the bound the sphere bound.
      if (nn > 0) normal /= nn;
      double thick = 0, rad = 0;
      for (unsigned k = I.clusterStart[cl]; k < I.clusterStart[cl + 1]; ++k)
        for (int v = 0; v < 3; ++v) {
          const Eigen::Map<const Eigen::Vector3d> y(&I.triVerts[9 * static_cast<std::size_t>(I.clusterTriangles[k]) + 3 * v]);
          const Eigen::Vector3d e = y - centre;
          const double p = e.dot(normal);
          thick = std::max(thick, std::abs(p));
          rad = std::max(rad, (e - p * normal).norm());
        }
      ClusterSlab& S = I.slabs[cl];
      for (int d = 0; d < 3; ++d) {
        S.c[d] = centre[d];
        S.n[d] = normal[d];
      }
      // Rounded up; the triangles are convex hulls of their corners, so corners bound them.
      S.halfThickness = thick * (1 + 1e-12) + 1e-12 * I.scale;
      S.radius = rad * (1 + 1e-12) + 1e-12 * I.scale;
      S.pad = pad;
    }
    // The triangles in lanes, for the AVX2 build's cluster tests (kClusterLanes triangles at most: 2 x 2
    // cells), on CPUs that can run it.
    if (detail::avx2EvaluationSupported()) {
      I.clusterSoA.assign(nC * kClusterSoA, 0.0);
      for (std::size_t cl = 0; cl < nC; ++cl) {
        const unsigned first = I.clusterStart[cl], count = I.clusterStart[cl + 1] - first;
        CARPUS_ASSERT(count >= 1 && count <= static_cast<unsigned>(kClusterLanes), "cluster of ", count, " triangles");
        double* soa = &I.clusterSoA[cl * kClusterSoA];
        for (int l = 0; l < kClusterLanes; ++l) {
          const unsigned f = I.clusterTriangles[first + std::min<unsigned>(static_cast<unsigned>(l), count - 1)];
          for (int coord = 0; coord < kSphereArray; ++coord)
            soa[coord * kClusterLanes + l] = I.triVerts[9 * static_cast<std::size_t>(f) + coord];
          for (int coord = 0; coord < 4; ++coord)
            soa[(kSphereArray + coord) * kClusterLanes + l] = I.spheres[4 * static_cast<std::size_t>(f) + coord];
          soa[kPadArray * kClusterLanes + l] = static_cast<double>(I.padST[f]);
        }
      }
    }
  }
  I.indexed = true;
}

SurfaceQuery::~SurfaceQuery() = default;
SurfaceQuery::SurfaceQuery(SurfaceQuery&&) noexcept = default;
SurfaceQuery& SurfaceQuery::operator=(SurfaceQuery&&) noexcept = default;

const ManifoldSurface& SurfaceQuery::surface() const { return impl_->surface; }
const Tessellation& SurfaceQuery::tessellation() const { return impl_->tess; }
double SurfaceQuery::tessellationError() const { return impl_->tessError; }

namespace {
// Whether p names a point of a surface with nQuads quads.
inline bool footInRange(const SurfacePoint& p, int nQuads) { return p.valid() && p.quad < nQuads; }

void checkFinite(const Eigen::Vector3d& x, Eigen::Index row) {
  if (!x.allFinite())
    CARPUS_THROW_INPUT("closest point: query point ", row, " has a non-finite coordinate (", x[0], ", ", x[1],
                       ", ", x[2], ")");
  if (beyondQueryRange(x))
    CARPUS_THROW_INPUT("closest point: query point ", row, " (", x[0], ", ", x[1], ", ", x[2],
                       ") has a coordinate beyond 1e150 mm, where squared distances overflow");
}

// A batch with one seed per row: the counts agree and every row is finite (named otherwise).
template <typename Seed>  // SurfacePoint or FootModel
void checkSeededBatch(const Eigen::Ref<const Eigen::MatrixX3d>& X, const std::vector<Seed>& seeds) {
  if (seeds.size() != static_cast<std::size_t>(X.rows()))
    CARPUS_THROW_INPUT("closest point: ", seeds.size(), " seeds for ", X.rows(), " points");
  for (Eigen::Index i = 0; i < X.rows(); ++i) checkFinite(X.row(i).transpose(), i);
}
}  // namespace

namespace {
// Per-thread candidate list of the single-point queries (no allocation per query once grown).
std::vector<Candidate>& candidateBuffer() {
  thread_local std::vector<Candidate> buffer;
  return buffer;
}

void requireIndex(bool indexed) {
  if (!indexed) CARPUS_THROW_INPUT("surface query built without an index (buildIndex = false): only warm-started queries are available");
}
void requireRayIndex(const detail::EmbreeScene& scene) {
  if (!scene.scene())
    CARPUS_THROW_INPUT("surface query built without its triangle BVH (buildIndex or rayIndex false): no ray casts or tessellation distances");
}
}  // namespace

ClosestPoint SurfaceQuery::closestPoint(const Eigen::Vector3d& x) const { return closestPoint(x, nullptr); }

ClosestPoint SurfaceQuery::closestPoint(const Eigen::Vector3d& x, FootModel* model) const {
  checkFinite(x, 0);
  requireIndex(impl_->indexed);
  return impl_->query(x, std::numeric_limits<double>::infinity(), candidateBuffer(), nullptr, model);
}

std::optional<ClosestPoint> SurfaceQuery::Impl::seeded(const SurfaceQuery& self, const Eigen::Vector3d& x,
                                                       const Refined& warm, double maxDistance, FootModel* model) const {
  // A refined seed within the cut-off proves the surface is: the culling test is needed only beyond.
  if (!(warm.distance2 <= maxDistance * maxDistance) && !self.mayBeWithin(x, maxDistance)) return std::nullopt;
  return query(x, std::sqrt(warm.distance2), candidateBuffer(), &warm, model);
}

template <typename Seed>
ClosestPoint SurfaceQuery::Impl::seededRow(const SurfaceQuery& self, const Eigen::Vector3d& x, const Seed& seed,
                                           FootModel* model) const {
  const double inf = std::numeric_limits<double>::infinity();
  if (!footOf(seed).valid()) return query(x, inf, candidateBuffer(), nullptr, model);
  return *seeded(self, x, refineFrom(x, seed), inf, model);
}

ClosestPoint SurfaceQuery::closestPointSeeded(const Eigen::Vector3d& x, const SurfacePoint& seed) const {
  // No cut-off: the cut-off test never runs and there is always an answer.
  return *closestPointSeeded(x, seed, std::numeric_limits<double>::infinity());
}

std::optional<ClosestPoint> SurfaceQuery::closestPointSeeded(const Eigen::Vector3d& x, const SurfacePoint& seed,
                                                             double maxDistance) const {
  checkFinite(x, 0);
  requireIndex(impl_->indexed);
  if (!footInRange(seed, impl_->surface.nQuads()))
    CARPUS_THROW_INPUT("closest point: invalid seed (quad ", seed.quad, ", s ", seed.s, ", t ", seed.t, ")");
  return impl_->seeded(*this, x, impl_->refine(x, seed), maxDistance, nullptr);
}

ClosestPoint SurfaceQuery::closestPointFrom(const Eigen::Vector3d& x, const SurfacePoint& seed) const {
  checkFinite(x, 0);
  if (!footInRange(seed, impl_->surface.nQuads()))
    CARPUS_THROW_INPUT("closest point: invalid seed (quad ", seed.quad, ", s ", seed.s, ", t ", seed.t, ")");
  return impl_->finish(x, impl_->refine(x, seed), 1);
}

namespace {
// Whether every value of a model is finite: v * 0 is 0 for a finite v and NaN for an infinite or NaN
// one, so the sum is 0 exactly when all are finite (no branch per value; Eigen's allFinite was a call
// per vector here, 2% of a warm model query).
inline bool modelFinite(const FootModel& m) {
  double z = m.w[0] * 0.0 + m.w[1] * 0.0;
  for (const Eigen::Vector3d* v : {&m.position, &m.du, &m.dv, &m.duu, &m.duv, &m.dvv})
    z += (*v)[0] * 0.0 + (*v)[1] * 0.0 + (*v)[2] * 0.0;
  return z == 0;
}

// What makes `seed` no valid seed of S, if anything: its foot out of range or, with a model, the
// model's chart not a corner of the foot's quad, a non-finite value, its coordinate outside the chart.
enum class SeedProblem { None, Foot, Chart, NonFinite, OutsideChart };
inline SeedProblem seedProblem(const ManifoldSurface& S, const FootModel& seed) {
  const SurfacePoint& p = seed.foot;
  if (!footInRange(p, S.nQuads())) return SeedProblem::Foot;
  if (!seed.hasModel()) return SeedProblem::None;
  const ChartAtlas& atlas = S.atlas();
  bool corner = false;
  for (int k = 0; k < 4; ++k) corner = corner || atlas.corner(p.quad, k).vertex == seed.chart;
  if (!corner) return SeedProblem::Chart;
  if (!modelFinite(seed)) return SeedProblem::NonFinite;
  if (!(seed.w.norm() < 1)) return SeedProblem::OutsideChart;
  return SeedProblem::None;
}

// Throws InvalidInput naming seedProblem's finding; `row` >= 0 names the batch row.
void checkSeedModel(const ManifoldSurface& S, const FootModel& seed, long row) {
  const SeedProblem problem = seedProblem(S, seed);
  if (problem == SeedProblem::None) return;
  // The row's name is built only for a message (once per row, it cost ~5% of a warm model query).
  const std::string where = row >= 0 ? "closest point: seed " + std::to_string(row) : std::string("closest point: seed");
  const SurfacePoint& p = seed.foot;
  switch (problem) {
    case SeedProblem::Foot: CARPUS_THROW_INPUT(where, " is invalid (quad ", p.quad, ", s ", p.s, ", t ", p.t, ")");
    case SeedProblem::Chart:
      CARPUS_THROW_INPUT(where, ": its model names chart ", seed.chart, ", not a corner of quad ", p.quad);
    case SeedProblem::NonFinite: CARPUS_THROW_INPUT(where, ": its model has a non-finite value");
    default: CARPUS_THROW_INPUT(where, ": its model's chart coordinate lies outside the chart (|w| >= 1)");
  }
}
}  // namespace

std::optional<ClosestPoint> SurfaceQuery::closestPointSeeded(const Eigen::Vector3d& x, const FootModel& seed,
                                                             double maxDistance, FootModel* model) const {
  checkFinite(x, 0);
  requireIndex(impl_->indexed);
  checkSeedModel(impl_->surface, seed, -1);
  return impl_->seeded(*this, x, impl_->refineFrom(x, seed), maxDistance, model);
}

ClosestPoint SurfaceQuery::closestPointFrom(const Eigen::Vector3d& x, const FootModel& seed, FootModel* model) const {
  checkFinite(x, 0);
  checkSeedModel(impl_->surface, seed, -1);
  return impl_->fromSeed(x, seed, model);
}

namespace {

// Every cache line of the `bytes` at p, fetched for writing.
inline void prefetchForWrite(const void* p, std::size_t bytes) {
  const char* b = static_cast<const char*>(p);
  for (std::size_t o = 0; o < bytes; o += 64) __builtin_prefetch(b + o, 1);
  __builtin_prefetch(b + bytes - 1, 1);
}

// a = min(a, i), atomically (the lowest bad row of a batch run in parallel).
inline void lowerTo(std::atomic<int>& a, int i) {
  int b = a.load();
  while (i < b && !a.compare_exchange_weak(b, i)) {
  }
}

std::vector<int> mortonOrder(const Eigen::Ref<const Eigen::MatrixX3d>& X) {
  const Eigen::Index n = X.rows();
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  if (n < 2) return order;
  const Eigen::RowVector3d lo = X.colwise().minCoeff(), hi = X.colwise().maxCoeff();
  const Eigen::RowVector3d ext = (hi - lo).cwiseMax(1e-300);
  auto spread = [](std::uint64_t v) {
    v &= 0x1fffff;
    v = (v | v << 32) & 0x1f00000000ffffULL;
    v = (v | v << 16) & 0x1f0000ff0000ffULL;
    v = (v | v << 8) & 0x100f00f00f00f00fULL;
    v = (v | v << 4) & 0x10c30c30c30c30c3ULL;
    v = (v | v << 2) & 0x1249249249249249ULL;
    return v;
  };
  // (code, index) pairs sorted directly: the same order as comparing codes then indices, without the
  // indirection.
  std::vector<std::pair<std::uint64_t, int>> code(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    std::uint64_t c = 0;
    for (int d = 0; d < 3; ++d) {
      const double u = (X(i, d) - lo[d]) / ext[d];
      c |= spread(static_cast<std::uint64_t>(std::clamp(u, 0.0, 1.0) * 2097151.0)) << d;
    }
    code[i] = {c, static_cast<int>(i)};
  }
  std::sort(code.begin(), code.end());
  for (Eigen::Index i = 0; i < n; ++i) order[i] = code[i].second;
  return order;
}

template <typename F>
void runParallel(int threads, int n, F&& body) {
  const int grain = 512;
  const int chunks = (n + grain - 1) / grain;
  auto work = [&] {
    tbb::parallel_for(0, chunks, [&](int c) { body(c * grain, std::min(n, (c + 1) * grain)); });
  };
  if (threads <= 0) {
    work();
  } else {
    tbb::task_arena arena(threads);
    arena.execute(work);
  }
}

}  // namespace

std::vector<ClosestPoint> SurfaceQuery::closestPoints(const Eigen::Ref<const Eigen::MatrixX3d>& X, int threads) const {
  return closestPoints(X, threads, nullptr);
}

std::vector<ClosestPoint> SurfaceQuery::closestPoints(const Eigen::Ref<const Eigen::MatrixX3d>& X, int threads,
                                                      std::vector<FootModel>* models) const {
  for (Eigen::Index i = 0; i < X.rows(); ++i) checkFinite(X.row(i).transpose(), i);
  requireIndex(impl_->indexed);
  const int n = static_cast<int>(X.rows());
  std::vector<ClosestPoint> out(n);
  if (models) models->assign(n, FootModel{});
  const std::vector<int> order = mortonOrder(X);
  runParallel(threads, n, [&](int begin, int end) {
    std::vector<Candidate> cands;
    cands.reserve(64);
    bool havePrev = false;
    Eigen::Vector3d prev;
    for (int k = begin; k < end; ++k) {
      const int i = order[k];
      // The queries run in Morton order, so their input rows and output entries are scattered over
      // the arrays: fetch the ones two queries ahead (a cold query takes ~2 us, a cache miss ~0.1 us).
      // 1M queries: 0.48 -> 0.52 M/s on one core (docs/benchmarks.md, twenty-third session).
      if (k + 2 < end) {
        const int j = order[k + 2];
        for (int c = 0; c < 3; ++c) __builtin_prefetch(X.data() + j + static_cast<Eigen::Index>(c) * X.outerStride());
        prefetchForWrite(&out[j], sizeof(ClosestPoint));
        if (models) prefetchForWrite(&(*models)[j], sizeof(FootModel));
      }
      const Eigen::Vector3d x = X.row(i).transpose();
      // Any surface point bounds the smooth distance from above: |x - S(prev)| >= d*.
      const double r0 = havePrev ? (x - prev).norm() : std::numeric_limits<double>::infinity();
      out[i] = impl_->query(x, r0, cands, nullptr, models ? &(*models)[i] : nullptr);
      prev = out[i].position;
      havePrev = true;
    }
  });
  return out;
}

std::vector<ClosestPoint> SurfaceQuery::closestPointsFrom(const Eigen::Ref<const Eigen::MatrixX3d>& X,
                                                          const std::vector<SurfacePoint>& seeds, int threads) const {
  checkSeededBatch(X, seeds);
  const int n = static_cast<int>(X.rows()), nQuads = impl_->surface.nQuads();
  std::vector<ClosestPoint> out(n);
  // Each row checks its seed as it runs and skips a bad one; the lowest bad row is named after the batch.
  std::atomic<int> firstBad{n};
  runParallel(threads, n, [&](int begin, int end) {
    for (int i = begin; i < end; ++i) {
      const SurfacePoint& seed = seeds[i];
      if (!footInRange(seed, nQuads)) {
        lowerTo(firstBad, i);
        continue;
      }
      const Eigen::Vector3d x = X.row(i).transpose();
      out[i] = impl_->finish(x, impl_->refine(x, seed), 1);
    }
  });
  const int bad = firstBad.load();
  if (bad < n)
    CARPUS_THROW_INPUT("closest point: seed ", bad, " is invalid (quad ", seeds[bad].quad, ", s ", seeds[bad].s, ", t ",
                       seeds[bad].t, ")");
  return out;
}

std::vector<ClosestPoint> SurfaceQuery::closestPointsFrom(const Eigen::Ref<const Eigen::MatrixX3d>& X,
                                                          const std::vector<FootModel>& seeds, int threads,
                                                          std::vector<FootModel>* models) const {
  checkSeededBatch(X, seeds);
  const ManifoldSurface& S = impl_->surface;
  const int n = static_cast<int>(X.rows());
  // With the answers' models wanted, every seed is checked before any model is written (`models` may
  // be the seeds' own vector). Without, each row checks its seed as it runs (one pass over the seeds
  // instead of two, ~3% of a warm query), skips a bad one, and the lowest bad row is named after the
  // batch, as by the check before it; nothing of the caller's is written either way.
  if (models)
    for (std::size_t i = 0; i < seeds.size(); ++i) checkSeedModel(S, seeds[i], static_cast<long>(i));
  std::vector<ClosestPoint> out(n);
  if (models && models != &seeds) models->resize(n);
  std::atomic<int> firstBad{n};
  runParallel(threads, n, [&](int begin, int end) {
    for (int i = begin; i < end; ++i) {
      if (!models) {
        if (seedProblem(S, seeds[i]) != SeedProblem::None) {
          lowerTo(firstBad, i);
          continue;
        }
        out[i] = impl_->fromSeed(X.row(i).transpose(), seeds[i], nullptr);
      } else {
        // A copy: (*models)[i] may be seeds[i], which the answer's model replaces (no row reads another's).
        const FootModel seed = seeds[i];
        out[i] = impl_->fromSeed(X.row(i).transpose(), seed, &(*models)[i]);
      }
    }
  });
  const int bad = firstBad.load();
  if (bad < n) checkSeedModel(S, seeds[bad], bad);
  return out;
}

std::vector<ClosestPoint> SurfaceQuery::closestPointsSeeded(const Eigen::Ref<const Eigen::MatrixX3d>& X,
                                                            const std::vector<SurfacePoint>& seeds, int threads) const {
  checkSeededBatch(X, seeds);
  for (std::size_t i = 0; i < seeds.size(); ++i)
    if (seeds[i].valid() && seeds[i].quad >= impl_->surface.nQuads())
      CARPUS_THROW_INPUT("closest point: seed ", i, " names quad ", seeds[i].quad, " of a surface with ",
                         impl_->surface.nQuads());
  requireIndex(impl_->indexed);
  const int n = static_cast<int>(X.rows());
  std::vector<ClosestPoint> out(n);
  runParallel(threads, n, [&](int begin, int end) {
    for (int i = begin; i < end; ++i) out[i] = impl_->seededRow(*this, X.row(i).transpose(), seeds[i], nullptr);
  });
  return out;
}

std::vector<ClosestPoint> SurfaceQuery::closestPointsSeeded(const Eigen::Ref<const Eigen::MatrixX3d>& X,
                                                            const std::vector<FootModel>& seeds, int threads,
                                                            std::vector<FootModel>* models) const {
  checkSeededBatch(X, seeds);
  requireIndex(impl_->indexed);
  for (std::size_t i = 0; i < seeds.size(); ++i)
    if (seeds[i].foot.valid()) checkSeedModel(impl_->surface, seeds[i], static_cast<long>(i));
  const int n = static_cast<int>(X.rows());
  std::vector<ClosestPoint> out(n);
  // As in closestPointsFrom, `models` may be the seeds' own vector (each row reads its seed first).
  if (models && models != &seeds) models->resize(n);
  runParallel(threads, n, [&](int begin, int end) {
    for (int i = begin; i < end; ++i) {
      const FootModel seed = seeds[i];  // a copy: (*models)[i] may be seeds[i]
      out[i] = impl_->seededRow(*this, X.row(i).transpose(), seed, models ? &(*models)[i] : nullptr);
    }
  });
  return out;
}

bool SurfaceQuery::mayBeWithin(const Eigen::Vector3d& x, double distance) const {
  checkFinite(x, 0);
  requireIndex(impl_->indexed);
  if (!(distance < std::numeric_limits<double>::infinity())) return true;
  if (distance < 0) return false;
  const Impl& I = *impl_;
  WithinState st;
  st.x = x - I.centre;
  st.triVerts = I.triVerts.data();
  st.spheres = I.spheres.data();
  st.padST = I.padST.data();
  st.limit = distance;
  st.reach = distance + I.padSTmax;
  st.clusterStart = I.clusterStart.data();
  st.clusterTriangles = I.clusterTriangles.data();
  st.slabs = I.slabs.data();
  I.clusters.pointQuery(st.x.data(), inflateRadius(st.reach, I.floatPad), withinCallback, &st);
  return st.found;
}

double SurfaceQuery::tessellationDistance(const Eigen::Vector3d& x, int* triangle) const {
  checkFinite(x, 0);
  requireIndex(impl_->indexed);
  requireRayIndex(impl_->scene);
  PointQueryState st;
  st.x = x - impl_->centre;
  st.triVerts = impl_->triVerts.data();
  impl_->scene.pointQuery(st.x.data(), std::numeric_limits<float>::infinity(), pointQueryCallback, &st);
  if (triangle) *triangle = st.bestTriangle;
  return st.best;
}

RayHit SurfaceQuery::intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction, double tMin,
                               double tMax) const {
  if (!origin.allFinite())
    CARPUS_THROW_INPUT("ray cast: origin (", origin[0], ", ", origin[1], ", ", origin[2], ") has a non-finite coordinate");
  if (beyondQueryRange(origin))
    CARPUS_THROW_INPUT("ray cast: origin (", origin[0], ", ", origin[1], ", ", origin[2], ") has a coordinate beyond 1e150 mm, where squared distances overflow");
  if (!direction.allFinite())
    CARPUS_THROW_INPUT("ray cast: direction (", direction[0], ", ", direction[1], ", ", direction[2],
                       ") has a non-finite coordinate");
  requireIndex(impl_->indexed);
  requireRayIndex(impl_->scene);
  const double dn = direction.norm();
  if (!(dn > 0)) CARPUS_THROW_INPUT("ray cast: direction must be non-zero");
  const Eigen::Vector3d d = direction / dn;
  const Impl& I = *impl_;
  RayHit out;
  // Embree on the tessellation, with the interval widened by the tessellation error.
  const Eigen::Vector3d o = origin - I.centre;
  RTCRayHit rh;
  rh.ray.org_x = static_cast<float>(o[0]);
  rh.ray.org_y = static_cast<float>(o[1]);
  rh.ray.org_z = static_cast<float>(o[2]);
  rh.ray.dir_x = static_cast<float>(d[0]);
  rh.ray.dir_y = static_cast<float>(d[1]);
  rh.ray.dir_z = static_cast<float>(d[2]);
  rh.ray.tnear = static_cast<float>(std::max(0.0, tMin - 4 * I.tessError));
  rh.ray.tfar = tMax > 1e30 ? std::numeric_limits<float>::infinity() : static_cast<float>(tMax + 4 * I.tessError);
  rh.ray.mask = 0xffffffff;
  rh.ray.flags = 0;
  rh.ray.time = 0;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.primID = RTC_INVALID_GEOMETRY_ID;
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  rtcIntersect1(I.scene.scene(), &ctx, &rh);
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return out;
  const unsigned f = rh.hit.primID;
  const Eigen::Vector3d bary(1.0 - rh.hit.u - rh.hit.v, rh.hit.u, rh.hit.v);
  SurfacePoint p = I.seedFromTriangle(f, bary);
  double t = rh.ray.tfar;
  // Newton on F(w, t) = S(w) - (origin + t d) = 0 in the nearest corner's chart.
  const ChartAtlas& atlas = I.surface.atlas();
  bool converged = false;
  for (int it = 0; it < I.options.maxIterations; ++it) {
    const int kb = ManifoldSurface::nearestCorner(p);
    const int v = atlas.corner(p.quad, kb).vertex;
    const Complex w0 = atlas.toChart(p, kb);
    const SurfaceJet J = I.surface.evaluateInChart(p, kb, 1);
    const Eigen::Vector3d F = J.position - origin - t * d;
    if (F.norm() <= 1e-13 * I.scale) {
      converged = true;
      break;
    }
    Eigen::Matrix3d A;
    A.col(0) = J.du;
    A.col(1) = J.dv;
    A.col(2) = -d;
    const Eigen::Vector3d step = A.partialPivLu().solve(-F);
    if (!step.allFinite()) break;
    Eigen::Vector2d sw(step[0], step[1]);
    if (sw.norm() > 0.5) sw *= 0.5 / sw.norm();
    Complex wn = w0 + Complex(sw[0], sw[1]);
    if (absFast(wn) > 0.97) wn *= 0.97 / absFast(wn);
    p = atlas.fromChart(v, wn);
    t += step[2];
  }
  if (!converged || t < tMin || t > tMax) {
    out.status = converged ? Status::Success : Status::NoConvergence;
    if (!converged) {
      // Fall back to the tessellation hit.
      out.hit = true;
      out.t = rh.ray.tfar;
      out.foot = I.seedFromTriangle(f, bary);
      out.position = origin + out.t * d;
      out.normal = I.surface.normal(out.foot);
    }
    return out;
  }
  out.hit = true;
  out.t = t;
  out.foot = p;
  out.position = I.surface.position(p);
  out.normal = I.surface.normal(p);
  return out;
}

}  // namespace carpus
