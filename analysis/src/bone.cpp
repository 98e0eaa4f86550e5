#include "carpus/analysis/bone.h"

#include <algorithm>
#include <cmath>

#include <tbb/parallel_for.h>

#include "carpus/surface/error.h"
#include "carpus/surface/mesh_query.h"
#include "carpus/surface/tessellation.h"

namespace carpus::analysis {

struct Bone::Impl {
  std::string name;
  std::optional<ManifoldSurface> surface;
  std::optional<SurfaceQuery> query;       // smooth bones: exact answers
  std::optional<TriangleMeshQuery> mesh;   // mesh bones: the mesh, exact answers (unset for smooth bones)
  // Distance grid (bone frame): lower bounds of the distance to the bone at cell centres, for O(1)
  // rejection of far points: d(x) >= grid(c) - |x - c| (distance is 1-Lipschitz).
  Eigen::Vector3d gridOrigin = Eigen::Vector3d::Zero();  // centre of cell (0, 0, 0)
  Eigen::Vector3i gridSize = Eigen::Vector3i::Zero();
  double gridStep = 1.0;
  std::vector<double> grid;

  // A lower bound of the distance from x to the bone (0 when unknown).
  double lowerBound(const Eigen::Vector3d& x) const {
    if (grid.empty()) return 0;
    const Eigen::Vector3d u = (x - gridOrigin) / gridStep;
    Eigen::Vector3i c;
    for (int k = 0; k < 3; ++k) c[k] = std::clamp(static_cast<int>(std::lround(u[k])), 0, gridSize[k] - 1);
    const Eigen::Vector3d centre = gridOrigin + gridStep * c.cast<double>();
    const double v = grid[(static_cast<std::size_t>(c[2]) * gridSize[1] + c[1]) * gridSize[0] + c[0]];
    return v - (x - centre).norm();
  }
  void buildGrid(const TriangleMeshQuery& index, double pad, double margin, double step) {
    gridStep = step;
    const Eigen::Vector3d lo = bounds.min().array() - margin, hi = bounds.max().array() + margin;
    for (int k = 0; k < 3; ++k) gridSize[k] = std::max(1, static_cast<int>(std::ceil((hi[k] - lo[k]) / step)) + 1);
    gridOrigin = lo;
    grid.assign(static_cast<std::size_t>(gridSize.prod()), 0.0);
    tbb::parallel_for(0, gridSize[2], [&](int z) {
      for (int y = 0; y < gridSize[1]; ++y)
        for (int x = 0; x < gridSize[0]; ++x) {
          const Eigen::Vector3d c = gridOrigin + step * Eigen::Vector3d(x, y, z);
          const auto p = index.closestPoint(c);
          grid[(static_cast<std::size_t>(z) * gridSize[1] + y) * gridSize[0] + x] = p ? p->distance - pad : 0.0;
        }
    });
  }
  Eigen::MatrixX3d samples, normals;
  Eigen::MatrixX3i triangles;
  std::vector<int> order, parent;  // warm-start traversal of the samples (see sampleOrder())
  void buildTraversal() {
    const int n = static_cast<int>(samples.rows());
    // Adjacency (CSR) from the triangles' edges.
    std::vector<int> count(static_cast<std::size_t>(n) + 1, 0);
    for (Eigen::Index f = 0; f < triangles.rows(); ++f)
      for (int k = 0; k < 3; ++k) {
        ++count[static_cast<std::size_t>(triangles(f, k)) + 1];
        ++count[static_cast<std::size_t>(triangles(f, (k + 1) % 3)) + 1];
      }
    for (int i = 0; i < n; ++i) count[i + 1] += count[i];
    std::vector<int> adj(static_cast<std::size_t>(count[n])), fill(count.begin(), count.end() - 1);
    for (Eigen::Index f = 0; f < triangles.rows(); ++f)
      for (int k = 0; k < 3; ++k) {
        const int a = triangles(f, k), b = triangles(f, (k + 1) % 3);
        adj[fill[a]++] = b;
        adj[fill[b]++] = a;
      }
    // Breadth-first from each unvisited sample in index order.
    order.clear();
    order.reserve(static_cast<std::size_t>(n));
    parent.assign(static_cast<std::size_t>(n), -1);
    std::vector<char> seen(static_cast<std::size_t>(n), 0);
    for (int r = 0; r < n; ++r) {
      if (seen[r]) continue;
      seen[r] = 1;
      std::size_t head = order.size();
      order.push_back(r);
      while (head < order.size()) {
        const int v = order[head++];
        for (int e = count[v]; e < count[v + 1]; ++e) {
          const int w = adj[e];
          if (seen[w]) continue;
          seen[w] = 1;
          parent[w] = v;
          order.push_back(w);
        }
      }
    }
  }
  std::vector<SurfacePoint> sites;
  Eigen::AlignedBox3d bounds;
  double tessError = 0;
};

namespace {

Eigen::MatrixX3i toTriangles(const PolygonMesh& m) {
  Eigen::MatrixX3i F(m.nFaces(), 3);
  for (int f = 0; f < m.nFaces(); ++f) F.row(f) << m.faces[f][0], m.faces[f][1], m.faces[f][2];
  return F;
}

BoneFoot fromClosest(const ClosestPoint& c) {
  BoneFoot b;
  b.position = c.position;
  b.normal = c.normal;
  b.distance = c.distance;
  b.signedDistance = c.signedDistance;
  b.site = c.foot;
  return b;
}

BoneFoot fromMeshPoint(const MeshPoint& p) {
  BoneFoot b;
  b.position = p.position;
  b.normal = p.normal;
  b.distance = p.distance;
  b.signedDistance = p.signedDistance;
  b.triangle = p.triangle;
  return b;
}

// Twice the largest gap between a triangle's centroid and the surface point at its parameter
// centroid (the largest gap of a small flat triangle is near its centroid).
double tessellationGap(const ManifoldSurface& surface, const Tessellation& tess) {
  double err = 0;
  for (int f = 0; f < tess.mesh.nFaces(); ++f) {
    const auto& face = tess.mesh.faces[static_cast<std::size_t>(f)];
    const SurfacePoint& a = tess.sites[face[0]];
    const SurfacePoint& b = tess.sites[face[1]];
    const SurfacePoint& c = tess.sites[face[2]];
    const SurfacePoint m{tess.triangleQuad[f], (a.s + b.s + c.s) / 3, (a.t + b.t + c.t) / 3};
    const Eigen::Vector3d flat = (tess.mesh.vertices.row(face[0]) + tess.mesh.vertices.row(face[1]) +
                                  tess.mesh.vertices.row(face[2])).transpose() / 3;
    err = std::max(err, (surface.position(m) - flat).norm());
  }
  return 2 * err;
}

constexpr double kGridMargin = 6.0;  // mm around the bone: beyond it the bounding box rejects
constexpr double kGridStep = 1.0;    // mm

}  // namespace

Bone Bone::fromSurface(const std::string& name, const ManifoldSurface& surface, const BoneOptions& options) {
  if (options.resolution < 1 || options.resolution > 64)
    CARPUS_THROW_INPUT("bone '", name, "': resolution must be in [1, 64], got ", options.resolution);
  if (options.indexResolution < 1 || options.indexResolution > 64)
    CARPUS_THROW_INPUT("bone '", name, "': index resolution must be in [1, 64], got ", options.indexResolution);
  auto impl = std::make_shared<Impl>();
  impl->name = name;
  impl->surface = surface;
  SurfaceQueryOptions qo;
  qo.resolution = options.indexResolution;
  impl->query.emplace(surface, qo);
  const Tessellation tess = tessellate(surface, options.resolution);
  impl->samples = tess.mesh.vertices;
  impl->normals = tess.mesh.normals;
  impl->triangles = toTriangles(tess.mesh);
  impl->sites = tess.sites;
  // Tessellation errors (sample triangles, the coarse mesh of the distance grid): see tessellationGap().
  const double ratio = static_cast<double>(options.indexResolution) / options.resolution;
  impl->tessError = std::max(tessellationGap(surface, tess), impl->query->tessellationError() * ratio * ratio);
  // The distance grid's lower bounds come from a coarse tessellation (2 cells per quad side), padded by
  // its distance bound to the smooth surface.
  const Tessellation coarse = tessellate(surface, std::min(2, options.resolution));
  const TriangleMeshQuery gridMesh(coarse.mesh, "bone '" + name + "'");
  const double coarseRatio = static_cast<double>(options.indexResolution) / std::min(2, options.resolution);
  const double gridMeshError =
      std::max(tessellationGap(surface, coarse), impl->query->tessellationError() * coarseRatio * coarseRatio);
  impl->bounds = Eigen::AlignedBox3d(impl->samples.colwise().minCoeff().transpose(),
                                     impl->samples.colwise().maxCoeff().transpose());
  impl->bounds.min().array() -= impl->tessError;
  impl->bounds.max().array() += impl->tessError;
  impl->buildGrid(gridMesh, gridMeshError, kGridMargin, kGridStep);
  impl->buildTraversal();
  return Bone(std::move(impl));
}

Bone Bone::fromMesh(const std::string& name, const PolygonMesh& mesh) {
  auto impl = std::make_shared<Impl>();
  impl->name = name;
  impl->mesh.emplace(mesh, "bone '" + name + "'");
  impl->samples = impl->mesh->vertices();
  impl->normals = impl->mesh->vertexNormals();
  impl->triangles = impl->mesh->triangles();
  impl->bounds = Eigen::AlignedBox3d(impl->samples.colwise().minCoeff().transpose(),
                                     impl->samples.colwise().maxCoeff().transpose());
  impl->buildGrid(*impl->mesh, 0.0, kGridMargin, kGridStep);
  impl->buildTraversal();
  return Bone(std::move(impl));
}

const std::string& Bone::name() const { return impl_->name; }
bool Bone::isSmooth() const { return impl_->surface.has_value(); }
const Eigen::MatrixX3d& Bone::samples() const { return impl_->samples; }
const Eigen::MatrixX3d& Bone::sampleNormals() const { return impl_->normals; }
const Eigen::MatrixX3i& Bone::triangles() const { return impl_->triangles; }
const std::vector<SurfacePoint>& Bone::sampleSites() const { return impl_->sites; }
const Eigen::AlignedBox3d& Bone::bounds() const { return impl_->bounds; }
const ManifoldSurface* Bone::surface() const { return impl_->surface ? &*impl_->surface : nullptr; }
double Bone::tessellationError() const { return impl_->tessError; }
const std::vector<int>& Bone::sampleOrder() const { return impl_->order; }
const std::vector<int>& Bone::sampleParent() const { return impl_->parent; }

std::optional<BoneFoot> Bone::closestPoint(const Eigen::Vector3d& x, double maxDistance) const {
  if (!x.allFinite()) CARPUS_THROW_INPUT("bone '", impl_->name, "': closest point of a non-finite point");
  const Impl& m = *impl_;
  if (m.surface) return closestPointSeeded(x, maxDistance, FootModel{}, nullptr, nullptr);  // no seed: cold
  if (std::isfinite(maxDistance) && m.lowerBound(x) > maxDistance) return std::nullopt;
  const auto p = m.mesh->closestPoint(x, maxDistance);
  if (!p) return std::nullopt;
  return fromMeshPoint(*p);
}

std::optional<BoneFoot> Bone::closestPointSeeded(const Eigen::Vector3d& x, double maxDistance, const BoneFoot& seed,
                                                 BoneFoot* exact) const {
  return closestPointSeeded(x, maxDistance, FootModel{seed.site}, exact, nullptr);  // a bare foot: no model
}

std::optional<BoneFoot> Bone::closestPointSeeded(const Eigen::Vector3d& x, double maxDistance, const FootModel& seed,
                                                 BoneFoot* exact, FootModel* model) const {
  const Impl& m = *impl_;
  if (exact) exact->distance = std::numeric_limits<double>::infinity();
  if (!m.surface) {
    auto f = closestPoint(x, maxDistance);
    if (exact && f) *exact = *f;
    return f;
  }
  if (!x.allFinite()) CARPUS_THROW_INPUT("bone '", m.name, "': closest point of a non-finite point");
  // Cheap rejections first: the distance grid's bound and the padded box (a test on the coarse
  // culling mesh before the certified cut-off test cost ~15% more map time).
  if (std::isfinite(maxDistance)) {
    if (m.lowerBound(x) > maxDistance) return std::nullopt;
    if (m.bounds.exteriorDistance(x) > maxDistance) return std::nullopt;
  }
  std::optional<ClosestPoint> c;
  if (!seed.foot.valid()) {
    // No seed: the certified cut-off test on the query's index, then the cold query, which also gives
    // the answer's model to seed the next one.
    if (std::isfinite(maxDistance) && !m.query->mayBeWithin(x, maxDistance)) return std::nullopt;
    c = m.query->closestPoint(x, model);
  } else {
    // The seeded query runs the certified cut-off test itself, only when the refined seed lies beyond.
    c = m.query->closestPointSeeded(x, seed, maxDistance, model);
    if (!c) return std::nullopt;
  }
  const BoneFoot f = fromClosest(*c);
  if (exact) *exact = f;
  if (f.distance > maxDistance) return std::nullopt;
  return f;
}

BoneFoot Bone::closestPointFrom(const Eigen::Vector3d& x, const BoneFoot& seed) const {
  const Impl& m = *impl_;
  if (!m.surface) return fromMeshPoint(*m.mesh->closestPoint(x));
  if (!seed.site.valid()) return fromClosest(m.query->closestPoint(x));
  return fromClosest(m.query->closestPointFrom(x, seed.site));
}

std::optional<double> Bone::intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction, double tMin,
                                      double tMax) const {
  const Impl& m = *impl_;
  if (!m.surface) {
    const auto h = m.mesh->intersect(origin, direction, tMin, tMax);
    if (!h) return std::nullopt;
    return h->t;
  }
  const RayHit h = m.query->intersect(origin, direction, tMin, tMax);
  if (!h.hit) return std::nullopt;
  return h.t;
}

}  // namespace carpus::analysis
