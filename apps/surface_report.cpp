// Summaries and tessellation meshes of manifold surfaces for the CLI (surface_report.h).
#include "surface_report.h"

#include <algorithm>
#include <cctype>
#include <limits>
#include <map>

#include "carpus/surface/continuity.h"
#include "carpus/surface/tessellation.h"
#include "commands.h"

namespace carpus::cli {

nlohmann::json structureSummary(const ManifoldSurface& S) {
  const SurfaceTopology& T = S.topology();
  const SurfaceOptions& o = T.options;
  nlohmann::json j;
  j["quads"] = S.nQuads();
  j["charts"] = S.nCharts();
  j["control_points"] = T.nControlPoints();
  j["generator_vertices"] = T.generator.nVertices();
  j["generator_edges"] = T.generator.nEdges();
  j["generator_faces"] = T.generator.nFaces();
  j["genus"] = T.generator.genus();
  j["boundary_loops"] = T.generator.nBoundaryLoops();
  j["components"] = T.generator.nComponents();
  j["levels"] = o.levels;
  j["k"] = continuityJson(o.k);
  j["degree"] = o.degree;
  j["grid"] = o.grid;
  return j;
}

nlohmann::json inspectSurface(const ManifoldSurface& S, const InspectOptions& options) {
  const SurfaceTopology& T = S.topology();
  const SurfaceOptions& o = T.options;
  nlohmann::json j = structureSummary(S);
  j["blend_inner"] = o.blendInner;
  j["blend_outer"] = o.blendOuter;

  // Valence histograms of the manifold polyhedron's vertices (= charts).
  std::map<int, int> interior, boundary;
  int extraordinary = 0;
  const PolyhedronTopology& M = T.manifold;
  for (int v = 0; v < M.nVertices(); ++v) {
    if (M.isBoundaryVertex(v)) {
      ++boundary[M.valence(v)];
    } else {
      ++interior[M.valence(v)];
      if (M.valence(v) != 4) ++extraordinary;
    }
  }
  auto histogram = [](const std::map<int, int>& h) {
    nlohmann::json out = nlohmann::json::object();
    for (const auto& [valence, count] : h) out[std::to_string(valence)] = count;
    return out;
  };
  j["valences"] = histogram(interior);
  j["boundary_valences"] = histogram(boundary);
  j["extraordinary_vertices"] = extraordinary;

  // Measured smoothness.
  j["partition_of_unity_samples"] = options.partitionSamples;
  j["partition_of_unity_max_error"] = partitionOfUnityError(S, options.partitionSamples);
  const int maxOrder = (o.k == kSmoothInfinity) ? 4 : o.k;
  const ContinuityReport report = measureContinuity(S, maxOrder, options.samplesPerEdge);
  j["continuity_max_order"] = maxOrder;
  j["continuity_edge_points"] = report.edgePoints;
  j["continuity_jumps"] = report.jumps;

  // Bounding box of the surface, sampled on a grid per quad.
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d hi = -lo;
  const int n = std::max(1, options.bboxResolution);
  for (int q = 0; q < S.nQuads(); ++q)
    for (int a = 0; a <= n; ++a)
      for (int b = 0; b <= n; ++b) {
        const Eigen::Vector3d x =
            S.position(SurfacePoint{q, static_cast<double>(a) / n, static_cast<double>(b) / n});
        lo = lo.cwiseMin(x);
        hi = hi.cwiseMax(x);
      }
  j["bbox_min"] = {lo.x(), lo.y(), lo.z()};
  j["bbox_max"] = {hi.x(), hi.y(), hi.z()};
  j["bbox_diagonal_mm"] = (hi - lo).norm();
  return j;
}

PolygonMesh tessellationMesh(const ManifoldSurface& S, int resolution, bool withCurvature) {
  Tessellation tess = tessellate(S, resolution);
  PolygonMesh mesh = std::move(tess.mesh);
  if (withCurvature) {
    const Eigen::Index n = mesh.vertices.rows();
    VertexScalar mean{"mean_curvature", Eigen::VectorXd(n)};
    VertexScalar gaussian{"gaussian_curvature", Eigen::VectorXd(n)};
    for (Eigen::Index v = 0; v < n; ++v) {
      const SurfaceGeometry g = S.geometry(tess.sites[static_cast<std::size_t>(v)]);
      mean.values[v] = g.meanCurvature();
      gaussian.values[v] = g.gaussianCurvature();
    }
    mesh.scalars.push_back(std::move(mean));
    mesh.scalars.push_back(std::move(gaussian));
  }
  return mesh;
}

namespace {

std::string lowerExtension(const std::string& path) {
  const auto slash = path.find_last_of('/');
  const auto dot = path.find_last_of('.');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return {};
  std::string ext = path.substr(dot);
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext;
}

}  // namespace

bool formatHasScalars(const std::string& path) {
  const std::string ext = lowerExtension(path);
  return ext == ".ply" || ext == ".vtk";
}

void checkMeshOutputFormat(const std::string& path) {
  const std::string ext = lowerExtension(path);
  if (ext == ".ply" || ext == ".obj" || ext == ".stl" || ext == ".vtk") return;
  throw UsageError(path + ": unsupported mesh output format '" + (ext.empty() ? "(no extension)" : ext) +
                   "'; use .ply, .obj, .stl or .vtk");
}

}  // namespace carpus::cli
