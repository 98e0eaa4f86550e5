#include "carpus/kinematics/inertial_frame.h"

#include <Eigen/Dense>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "carpus/surface/error.h"

namespace carpus::kinematics {

namespace {

std::string prefix(const std::string& context) { return context.empty() ? std::string() : context + ": "; }

std::uint64_t edgeKey(int u, int v) {
  return (static_cast<std::uint64_t>(static_cast<std::uint32_t>(u)) << 32) |
         static_cast<std::uint64_t>(static_cast<std::uint32_t>(v));
}

void checkClosedOriented(const PolygonMesh& mesh, const std::string& context) {
  const int nv = mesh.nVertices();
  if (nv < 4) CARPUS_THROW_INPUT(prefix(context), "mesh has ", nv, " vertices (a closed solid needs >= 4)");
  if (mesh.nFaces() < 4)
    CARPUS_THROW_INPUT(prefix(context), "mesh has ", mesh.nFaces(), " faces (a closed solid needs >= 4)");
  for (int i = 0; i < nv; ++i)
    if (!mesh.vertices.row(i).allFinite())
      CARPUS_THROW_INPUT(prefix(context), "vertex ", i, " has a non-finite coordinate");
  std::vector<std::uint64_t> edges;
  edges.reserve(static_cast<size_t>(mesh.nFaces()) * 3);
  for (int f = 0; f < mesh.nFaces(); ++f) {
    const std::vector<int>& face = mesh.faces[static_cast<size_t>(f)];
    if (face.size() < 3)
      CARPUS_THROW_INPUT(prefix(context), "face ", f, " has ", face.size(), " vertices (expected >= 3)");
    for (size_t k = 0; k < face.size(); ++k) {
      const int u = face[k], v = face[(k + 1) % face.size()];
      if (u < 0 || u >= nv)
        CARPUS_THROW_INPUT(prefix(context), "face ", f, " has vertex index ", u, " (mesh has ", nv,
                           " vertices)");
      if (u == v) CARPUS_THROW_INPUT(prefix(context), "face ", f, " repeats vertex ", u, " on an edge");
      edges.push_back(edgeKey(u, v));
    }
  }
  std::sort(edges.begin(), edges.end());
  for (size_t k = 1; k < edges.size(); ++k)
    if (edges[k] == edges[k - 1])
      CARPUS_THROW_INPUT(prefix(context), "edge (", edges[k] >> 32, ", ", edges[k] & 0xffffffffu,
                         ") is traversed twice in the same direction: non-manifold edge or inconsistent "
                         "face orientation");
  size_t boundary = 0;
  std::uint64_t first = 0;
  for (std::uint64_t e : edges) {
    const int u = static_cast<int>(e >> 32), v = static_cast<int>(e & 0xffffffffu);
    if (!std::binary_search(edges.begin(), edges.end(), edgeKey(v, u))) {
      if (boundary == 0) first = e;
      ++boundary;
    }
  }
  if (boundary > 0)
    CARPUS_THROW_INPUT(prefix(context), "mesh is not closed: ", boundary, " boundary edge",
                       boundary == 1 ? "" : "s", " (edges with one face; first: vertices ", first >> 32, " -> ",
                       first & 0xffffffffu, "); the inertial properties need a closed surface");
}

// Calls fn(a, b, c) for each fan triangle of each face, vertices relative to `origin`.
template <typename Fn>
void forEachTriangle(const PolygonMesh& mesh, const Eigen::Vector3d& origin, Fn&& fn) {
  for (const std::vector<int>& face : mesh.faces) {
    const Eigen::Vector3d a = mesh.vertices.row(face[0]).transpose() - origin;
    for (size_t k = 1; k + 1 < face.size(); ++k) {
      const Eigen::Vector3d b = mesh.vertices.row(face[k]).transpose() - origin;
      const Eigen::Vector3d c = mesh.vertices.row(face[k + 1]).transpose() - origin;
      fn(a, b, c);
    }
  }
}

}  // namespace

InertialProperties inertialProperties(const PolygonMesh& mesh, const std::string& context) {
  checkClosedOriented(mesh, context);

  // Pass 1: volume and centroid from the signed tetrahedra (origin, a, b, c), origin = vertex mean (keeps
  // the sums well conditioned for meshes far from the coordinate origin).
  const Eigen::Vector3d shift = mesh.vertices.colwise().mean().transpose();
  double sixV = 0.0;
  Eigen::Vector3d first = Eigen::Vector3d::Zero();  // 24 * integral of x dV
  forEachTriangle(mesh, shift, [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
    const double det = a.dot(b.cross(c));
    sixV += det;
    first += det * (a + b + c);
  });
  const double volume = sixV / 6.0;
  const Eigen::Vector3d extent =
      mesh.vertices.colwise().maxCoeff().transpose() - mesh.vertices.colwise().minCoeff().transpose();
  const double scale = extent.prod();
  if (volume < 0.0 && std::abs(volume) > 1e-12 * scale)
    CARPUS_THROW_INPUT(prefix(context), "mesh has negative volume ", volume,
                       " mm^3: inverted orientation (faces must be counter-clockwise seen from outside)");
  if (!(volume > 1e-12 * scale))
    CARPUS_THROW_INPUT(prefix(context), "mesh encloses zero volume (", volume, " mm^3)");
  const Eigen::Vector3d centroidRel = first / (24.0 * volume);
  const Eigen::Vector3d centroid = shift + centroidRel;

  // Pass 2: second moments about the centroid, integral x x^T dV over a tetrahedron (0, a, b, c) is
  // det/120 (a a^T + b b^T + c c^T + s s^T), s = a + b + c.
  Eigen::Matrix3d second = Eigen::Matrix3d::Zero();
  forEachTriangle(mesh, centroid, [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
    const double det = a.dot(b.cross(c));
    const Eigen::Vector3d s = a + b + c;
    second += (det / 120.0) * (a * a.transpose() + b * b.transpose() + c * c.transpose() + s * s.transpose());
  });
  second = 0.5 * (second + second.transpose());

  InertialProperties out;
  out.volume = volume;
  out.centroid = centroid;
  out.inertia = second.trace() * Eigen::Matrix3d::Identity() - second;

  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(out.inertia);
  out.principalMoments = eig.eigenvalues();  // increasing
  Eigen::Matrix3d axes = eig.eigenvectors();
  const double top = out.principalMoments(2);
  out.relativeMomentGap =
      top > 0.0 ? std::min(out.principalMoments(1) - out.principalMoments(0),
                           out.principalMoments(2) - out.principalMoments(1)) / top
                : 0.0;

  // Third moments along each axis: integral (e . x)^3 over a tetrahedron (0, a, b, c) is
  // V/20 * h3(la, lb, lc), h3 the complete homogeneous symmetric polynomial of degree 3.
  auto thirdMoments = [&](const Eigen::Matrix3d& e) {
    Eigen::Vector3d m = Eigen::Vector3d::Zero();
    forEachTriangle(mesh, centroid, [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
      const double tetV = a.dot(b.cross(c)) / 6.0;
      const Eigen::Vector3d la = e.transpose() * a, lb = e.transpose() * b, lc = e.transpose() * c;
      for (int i = 0; i < 3; ++i) {
        const double x = la(i), y = lb(i), z = lc(i);
        const double h3 = x * x * x + y * y * y + z * z * z + x * x * (y + z) + y * y * (x + z) +
                          z * z * (x + y) + x * y * z;
        m(i) += tetV / 20.0 * h3;
      }
    });
    return m;
  };
  Eigen::Vector3d m3 = thirdMoments(axes);
  for (int i = 0; i < 2; ++i) {
    const double mu2 = axes.col(i).dot(second * axes.col(i));  // integral (e . x)^2 dV
    const double sigma = std::sqrt(std::max(mu2, 0.0) / volume);
    double sign = 1.0;
    if (std::abs(m3(i)) > 1e-3 * volume * sigma * sigma * sigma) {
      sign = m3(i) > 0.0 ? 1.0 : -1.0;
    } else {
      Eigen::Index k = 0;
      axes.col(i).cwiseAbs().maxCoeff(&k);
      sign = axes(k, i) > 0.0 ? 1.0 : -1.0;
    }
    axes.col(i) *= sign;
    m3(i) *= sign;
  }
  axes.col(2) = axes.col(0).cross(axes.col(1)).normalized();
  out.axes = axes;
  out.thirdMoments = Eigen::Vector3d(m3(0), m3(1), thirdMoments(axes)(2));
  out.frame = RigidTransform{axes, centroid};
  return out;
}

RigidTransform frameFromLandmarks(const Eigen::Vector3d& origin, const Eigen::Vector3d& primaryPoint,
                                  const Eigen::Vector3d& secondaryPoint, int primaryAxis, int secondaryAxis,
                                  const std::string& context) {
  if (!origin.allFinite() || !primaryPoint.allFinite() || !secondaryPoint.allFinite())
    CARPUS_THROW_INPUT(prefix(context), "landmark frame: a landmark has a non-finite coordinate");
  if (primaryAxis < 0 || primaryAxis > 2 || secondaryAxis < 0 || secondaryAxis > 2 || primaryAxis == secondaryAxis)
    CARPUS_THROW_INPUT(prefix(context), "landmark frame: axes ", primaryAxis, " and ", secondaryAxis,
                       " (expected two different axes of 0 = x, 1 = y, 2 = z)");
  const Eigen::Vector3d d1 = primaryPoint - origin;
  const Eigen::Vector3d d2 = secondaryPoint - origin;
  const double len1 = d1.norm(), len2 = d2.norm();
  if (!(len1 > 0.0)) CARPUS_THROW_INPUT(prefix(context), "landmark frame: the primary point equals the origin");
  if (!(len2 > 0.0)) CARPUS_THROW_INPUT(prefix(context), "landmark frame: the secondary point equals the origin");
  const Eigen::Vector3d e1 = d1 / len1;
  const Eigen::Vector3d perp = d2 - e1.dot(d2) * e1;
  const double sinAngle = perp.norm() / len2;
  if (!(sinAngle > 1e-6))
    CARPUS_THROW_INPUT(prefix(context), "landmark frame: the landmarks are collinear (angle between the "
                       "directions ", std::asin(std::min(1.0, sinAngle)), " rad)");
  const Eigen::Vector3d e2 = perp.normalized();
  const int third = 3 - primaryAxis - secondaryAxis;
  // (primary, secondary, third) cyclic -> third = primary x secondary; otherwise secondary x primary.
  const bool cyclic = (secondaryAxis - primaryAxis + 3) % 3 == 1;
  Eigen::Matrix3d r;
  r.col(primaryAxis) = e1;
  r.col(secondaryAxis) = e2;
  r.col(third) = cyclic ? e1.cross(e2) : e2.cross(e1);
  return RigidTransform{r, origin};
}

}  // namespace carpus::kinematics
