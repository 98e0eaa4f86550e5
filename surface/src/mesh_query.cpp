#include "carpus/surface/mesh_query.h"

#include <embree3/rtcore.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <unordered_map>
#include <vector>

#include "carpus/surface/closest_point.h"
#include "carpus/surface/error.h"
#include "embree_device.h"

namespace carpus {

namespace {

struct QueryState {
  Eigen::Vector3d x;  // centred query point
  double best = std::numeric_limits<double>::infinity();
  double bestArea = 0;
  int triangle = -1;
  Eigen::Vector3d bary = Eigen::Vector3d::Zero();
  const double* vertices = nullptr;  // centred, interleaved
  const int* triangles = nullptr;
  const double* areas = nullptr;
};

float roundUp(double r) {
  if (!std::isfinite(r) || r > 1e30) return std::numeric_limits<float>::infinity();
  const float f = static_cast<float>(r * (1.0 + 1e-5) + 1e-6);
  return std::nextafter(f, std::numeric_limits<float>::infinity());
}

bool queryCallback(RTCPointQueryFunctionArguments* args) {
  auto* q = static_cast<QueryState*>(args->userPtr);
  const unsigned f = args->primID;
  const int* t = q->triangles + 3 * static_cast<std::size_t>(f);
  const Eigen::Map<const Eigen::Vector3d> a(q->vertices + 3 * t[0]), b(q->vertices + 3 * t[1]),
      c(q->vertices + 3 * t[2]);
  Eigen::Vector3d bary;
  const Eigen::Vector3d y = closestPointOnTriangle(q->x, a, b, c, &bary);
  const double d = (y - q->x).norm();
  // Ties (a shared vertex or edge): the proper triangle wins over a degenerate one, then the lower index.
  const bool better = d < q->best || (d == q->best && (q->areas[f] > q->bestArea ||
                                                       (q->areas[f] == q->bestArea && static_cast<int>(f) < q->triangle)));
  if (!better) return false;
  q->best = d;
  q->bestArea = q->areas[f];
  q->triangle = static_cast<int>(f);
  q->bary = bary;
  const float r = roundUp(d);
  if (r < args->query->radius) {
    args->query->radius = r;
    return true;
  }
  return false;
}

struct AnyState {
  Eigen::Vector3d x;
  double radius = 0;
  bool found = false;
  const double* vertices = nullptr;
  const int* triangles = nullptr;
};

bool anyCallback(RTCPointQueryFunctionArguments* args) {
  auto* q = static_cast<AnyState*>(args->userPtr);
  if (q->found) return false;
  const int* t = q->triangles + 3 * static_cast<std::size_t>(args->primID);
  const Eigen::Map<const Eigen::Vector3d> a(q->vertices + 3 * t[0]), b(q->vertices + 3 * t[1]),
      c(q->vertices + 3 * t[2]);
  if ((closestPointOnTriangle(q->x, a, b, c) - q->x).norm() <= q->radius) {
    q->found = true;
    args->query->radius = 0;  // prune the rest of the traversal
    return true;
  }
  return false;
}

}  // namespace

struct TriangleMeshQuery::Impl {
  Eigen::MatrixX3d V;
  Eigen::MatrixX3i F;
  Eigen::MatrixX3d vertexNormals;
  std::vector<Eigen::Vector3d> faceNormals;   // unit (zero for degenerate triangles)
  std::vector<Eigen::Vector3d> edgeNormals;   // 3 per triangle: edge k = corner k -> k+1
  std::vector<double> areas;
  std::vector<double> centred;                // interleaved, minus centre
  std::vector<int> tri;
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  double totalArea = 0;
  bool closed = false;
  detail::EmbreeScene scene;

  Eigen::Vector3d featureNormal(int f, const Eigen::Vector3d& bary) const {
    int zeros = 0, nonzero = -1, zero = -1;
    for (int k = 0; k < 3; ++k) {
      if (bary[k] == 0) {
        ++zeros;
        zero = k;
      } else {
        nonzero = k;
      }
    }
    if (zeros == 2) return vertexNormals.row(F(f, nonzero)).transpose();
    if (zeros == 1) return edgeNormals[3 * f + (zero + 1) % 3];  // the edge opposite corner `zero`
    return faceNormals[f];
  }
};

TriangleMeshQuery::TriangleMeshQuery(const PolygonMesh& mesh, const std::string& name) : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  const int nv = mesh.nVertices();
  if (nv == 0 || mesh.nFaces() == 0) CARPUS_THROW_INPUT(name, ": the mesh has no ", nv == 0 ? "vertices" : "faces");
  for (int i = 0; i < nv; ++i)
    if (!mesh.vertices.row(i).allFinite()) CARPUS_THROW_INPUT(name, ": vertex ", i, " has a non-finite coordinate");
  std::vector<std::array<int, 3>> tris;
  for (int f = 0; f < mesh.nFaces(); ++f) {
    const auto& face = mesh.faces[f];
    if (face.size() < 3) CARPUS_THROW_INPUT(name, ": face ", f, " has ", face.size(), " vertices (at least 3 needed)");
    for (int v : face)
      if (v < 0 || v >= nv) CARPUS_THROW_INPUT(name, ": face ", f, " has vertex index ", v, " out of range [0, ", nv, ")");
    for (std::size_t k = 1; k + 1 < face.size(); ++k) tris.push_back({face[0], face[k], face[k + 1]});
  }
  m.V = mesh.vertices;
  m.F.resize(static_cast<Eigen::Index>(tris.size()), 3);
  for (std::size_t i = 0; i < tris.size(); ++i) m.F.row(static_cast<Eigen::Index>(i)) << tris[i][0], tris[i][1], tris[i][2];
  const int nt = static_cast<int>(m.F.rows());

  m.faceNormals.resize(nt);
  m.areas.resize(nt);
  m.vertexNormals = Eigen::MatrixX3d::Zero(nv, 3);
  for (int f = 0; f < nt; ++f) {
    const Eigen::Vector3d a = m.V.row(m.F(f, 0)), b = m.V.row(m.F(f, 1)), c = m.V.row(m.F(f, 2));
    const Eigen::Vector3d n = (b - a).cross(c - a);
    const double len = n.norm();
    m.areas[f] = 0.5 * len;
    m.totalArea += m.areas[f];
    m.faceNormals[f] = len > 0 ? Eigen::Vector3d(n / len) : Eigen::Vector3d::Zero();
    const Eigen::Vector3d p[3] = {a, b, c};
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3d e1 = p[(k + 1) % 3] - p[k], e2 = p[(k + 2) % 3] - p[k];
      const double l1 = e1.norm(), l2 = e2.norm();
      if (l1 == 0 || l2 == 0 || len == 0) continue;
      const double angle = std::acos(std::clamp(e1.dot(e2) / (l1 * l2), -1.0, 1.0));
      m.vertexNormals.row(m.F(f, k)) += angle * m.faceNormals[f].transpose();
    }
  }
  if (!(m.totalArea > 0)) CARPUS_THROW_INPUT(name, ": every triangle of the mesh has zero area");
  for (int i = 0; i < nv; ++i) {
    const double l = m.vertexNormals.row(i).norm();
    if (l > 0) m.vertexNormals.row(i) /= l;
  }

  // Edges: pseudo-normal = sum of the unit normals of the two triangles (normalised); closedness.
  std::unordered_map<std::uint64_t, std::vector<int>> edges;  // undirected key -> half-edges 3f+k
  edges.reserve(3 * static_cast<std::size_t>(nt));
  auto key = [](int a, int b) {
    const auto lo = static_cast<std::uint64_t>(std::min(a, b)), hi = static_cast<std::uint64_t>(std::max(a, b));
    return (lo << 32) | hi;
  };
  for (int f = 0; f < nt; ++f)
    for (int k = 0; k < 3; ++k) edges[key(m.F(f, k), m.F(f, (k + 1) % 3))].push_back(3 * f + k);
  m.edgeNormals.assign(3 * static_cast<std::size_t>(nt), Eigen::Vector3d::Zero());
  m.closed = true;
  for (const auto& [k, halfEdges] : edges) {
    Eigen::Vector3d n = Eigen::Vector3d::Zero();
    for (int h : halfEdges) n += m.faceNormals[h / 3];
    if (n.norm() > 0) n.normalize();
    for (int h : halfEdges) m.edgeNormals[h] = n.norm() > 0 ? n : m.faceNormals[h / 3];
    if (halfEdges.size() != 2) {
      m.closed = false;
    } else {
      const int f0 = halfEdges[0] / 3, k0 = halfEdges[0] % 3, f1 = halfEdges[1] / 3, k1 = halfEdges[1] % 3;
      if (m.F(f0, k0) != m.F(f1, (k1 + 1) % 3)) m.closed = false;  // same direction: inconsistent orientation
    }
  }

  m.centre = 0.5 * (m.V.colwise().minCoeff() + m.V.colwise().maxCoeff()).transpose();
  m.centred.resize(3 * static_cast<std::size_t>(nv));
  std::vector<float> fv(3 * static_cast<std::size_t>(nv));
  for (int i = 0; i < nv; ++i)
    for (int c = 0; c < 3; ++c) {
      m.centred[3 * i + c] = m.V(i, c) - m.centre[c];
      fv[3 * i + c] = static_cast<float>(m.centred[3 * i + c]);
    }
  m.tri.resize(3 * static_cast<std::size_t>(nt));
  std::vector<unsigned> idx(3 * static_cast<std::size_t>(nt));
  for (int f = 0; f < nt; ++f)
    for (int k = 0; k < 3; ++k) {
      m.tri[3 * f + k] = m.F(f, k);
      idx[3 * f + k] = static_cast<unsigned>(m.F(f, k));
    }
  m.scene = detail::EmbreeScene::triangles(fv, idx);
}

TriangleMeshQuery::~TriangleMeshQuery() = default;
TriangleMeshQuery::TriangleMeshQuery(TriangleMeshQuery&&) noexcept = default;
TriangleMeshQuery& TriangleMeshQuery::operator=(TriangleMeshQuery&&) noexcept = default;

const Eigen::MatrixX3d& TriangleMeshQuery::vertices() const { return impl_->V; }
const Eigen::MatrixX3i& TriangleMeshQuery::triangles() const { return impl_->F; }
const Eigen::MatrixX3d& TriangleMeshQuery::vertexNormals() const { return impl_->vertexNormals; }
bool TriangleMeshQuery::isClosed() const { return impl_->closed; }
double TriangleMeshQuery::area() const { return impl_->totalArea; }

std::optional<MeshPoint> TriangleMeshQuery::closestPoint(const Eigen::Vector3d& x, double maxDistance) const {
  if (!x.allFinite()) CARPUS_THROW_INPUT("closest point on a mesh: the query point (", x.transpose(), ") is not finite");
  if (std::isnan(maxDistance) || maxDistance < 0)
    CARPUS_THROW_INPUT("closest point on a mesh: maxDistance must be >= 0, got ", maxDistance);
  const Impl& m = *impl_;
  QueryState q;
  q.x = x - m.centre;
  q.vertices = m.centred.data();
  q.triangles = m.tri.data();
  q.areas = m.areas.data();
  // The float query point differs from x by ~1e-7 relative: widen the radius by that much.
  const double slack = 4e-7 * (q.x.cwiseAbs().maxCoeff() + 1.0);
  m.scene.pointQuery(q.x.data(), roundUp(maxDistance + slack), queryCallback, &q);
  if (q.triangle < 0 || q.best > maxDistance) return std::nullopt;
  MeshPoint out;
  out.triangle = q.triangle;
  out.barycentric = q.bary;
  out.position = m.V.row(m.F(q.triangle, 0)).transpose() * q.bary[0] + m.V.row(m.F(q.triangle, 1)).transpose() * q.bary[1] +
                 m.V.row(m.F(q.triangle, 2)).transpose() * q.bary[2];
  out.distance = q.best;
  Eigen::Vector3d n = m.featureNormal(q.triangle, q.bary);
  if (n.norm() == 0) n = Eigen::Vector3d::UnitZ();
  out.normal = n;
  out.signedDistance = (x - out.position).dot(n) < 0 ? -out.distance : out.distance;
  return out;
}

bool TriangleMeshQuery::anyWithin(const Eigen::Vector3d& x, double maxDistance) const {
  if (!x.allFinite()) CARPUS_THROW_INPUT("closest point on a mesh: the query point (", x.transpose(), ") is not finite");
  const Impl& m = *impl_;
  AnyState q;
  q.x = x - m.centre;
  q.radius = maxDistance;
  q.vertices = m.centred.data();
  q.triangles = m.tri.data();
  m.scene.pointQuery(q.x.data(), roundUp(maxDistance + 4e-7 * (q.x.cwiseAbs().maxCoeff() + 1.0)), anyCallback, &q);
  return q.found;
}

std::optional<MeshRayHit> TriangleMeshQuery::intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction,
                                                       double tMin, double tMax) const {
  if (!origin.allFinite() || !direction.allFinite() || direction.norm() == 0)
    CARPUS_THROW_INPUT("ray cast on a mesh: the origin and direction must be finite and the direction non-zero");
  const Impl& m = *impl_;
  const Eigen::Vector3d d = direction.normalized();
  // Embree needs tnear >= 0: start the float ray at t = min(tMin, 0).
  const double shift = std::min(tMin, 0.0);
  const Eigen::Vector3d o = origin + shift * d - m.centre;
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  RTCRayHit rh;
  rh.ray.org_x = static_cast<float>(o[0]);
  rh.ray.org_y = static_cast<float>(o[1]);
  rh.ray.org_z = static_cast<float>(o[2]);
  rh.ray.dir_x = static_cast<float>(d[0]);
  rh.ray.dir_y = static_cast<float>(d[1]);
  rh.ray.dir_z = static_cast<float>(d[2]);
  const double slack = 1e-5 * (o.cwiseAbs().maxCoeff() + 1.0);
  rh.ray.tnear = static_cast<float>(std::max(0.0, tMin - shift - slack));
  rh.ray.tfar = tMax > 1e30 ? std::numeric_limits<float>::infinity() : static_cast<float>(tMax - shift + slack);
  rh.ray.mask = 0xFFFFFFFFu;
  rh.ray.flags = 0;
  rh.ray.time = 0;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(m.scene.scene(), &context, &rh);
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return std::nullopt;
  const int f = static_cast<int>(rh.hit.primID);
  // Double-precision ray/plane intersection with the hit triangle.
  const Eigen::Vector3d a = m.V.row(m.F(f, 0)), b = m.V.row(m.F(f, 1)), c = m.V.row(m.F(f, 2));
  const Eigen::Vector3d n = m.faceNormals[f];
  double t = rh.ray.tfar;
  const double denom = n.dot(d);
  if (std::abs(denom) > 1e-12) t = n.dot(a - origin) / denom;
  if (t < tMin || t > tMax) return std::nullopt;
  MeshRayHit hit;
  hit.triangle = f;
  hit.t = t;
  hit.position = origin + t * d;
  hit.normal = n.norm() > 0 ? n : Eigen::Vector3d::UnitZ();
  (void)b;
  (void)c;
  return hit;
}

}  // namespace carpus
