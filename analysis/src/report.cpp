#include "carpus/analysis/report.h"

#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <iomanip>
#include <sstream>

#include "carpus/analysis/render.h"
#include "carpus/surface/atomic_file.h"
#include "carpus/surface/error.h"
#include "carpus/surface/mesh_io.h"

namespace carpus::analysis {

using Json = nlohmann::ordered_json;

namespace {

Json vec(const Eigen::Vector3d& v) { return Json::array({v.x(), v.y(), v.z()}); }
Json num(double x) { return std::isfinite(x) ? Json(x) : Json(nullptr); }

std::string fileStem(const Scene& s, const PairResult& r) {
  std::string stem = s.positions[r.position] + "_" + s.bones[r.a].name() + "_" + s.bones[r.b].name();
  for (char& c : stem)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.')) c = '_';
  return stem;
}

std::string csvNumber(double x) {
  if (!std::isfinite(x)) return "";
  std::ostringstream os;
  os << std::setprecision(10) << x;
  return os.str();
}

}  // namespace

std::string resultsJson(const Scene& scene, const SceneAnalysis& a) {
  Json j;
  j["positions"] = scene.positions;
  Json bones = Json::array();
  for (const Bone& b : scene.bones) bones.push_back(b.name());
  j["bones"] = bones;
  Json pairs = Json::array();
  for (const auto& [p, q] : a.pairs) pairs.push_back({scene.bones[p].name(), scene.bones[q].name()});
  j["pairs"] = pairs;
  j["thresholds_mm"] = scene.thresholds;
  j["max_distance_mm"] = scene.maxDistance;
  if (scene.targetArea) j["target_area_mm2"] = *scene.targetArea;
  Json results = Json::array();
  for (const PairResult& r : a.results) {
    Json e;
    e["position"] = scene.positions[r.position];
    e["pair"] = {scene.bones[r.a].name(), scene.bones[r.b].name()};
    e["min_distance_mm"] = num(r.minimum.distance);
    if (std::isfinite(r.minimum.distance)) {
      e["closest_point_a"] = vec(r.minimum.onA);
      e["closest_point_b"] = vec(r.minimum.onB);
    }
    e["interpenetrating"] = r.minimum.interpenetrating;
    e["penetrating_samples"] = r.penetrating;
    Json contacts = Json::array();
    for (std::size_t t = 0; t < r.contacts.size(); ++t) {
      const ContactRegion& c = r.contacts[t];
      Json cj;
      cj["threshold_mm"] = c.threshold;
      cj["area_mm2"] = c.area;
      cj["centroid"] = c.area > 0 ? vec(c.centroid) : Json(nullptr);
      cj["centroid_in_a"] = c.area > 0 ? vec(r.centroidsInA[t]) : Json(nullptr);
      cj["mean_distance_mm"] = c.area > 0 ? Json(c.meanDistance) : Json(nullptr);
      contacts.push_back(cj);
    }
    e["contacts"] = contacts;
    if (scene.targetArea) e["threshold_for_target_mm"] = r.targetThreshold ? Json(*r.targetThreshold) : Json(nullptr);
    results.push_back(e);
  }
  j["results"] = results;
  // Contact centroid paths across positions, in bone a's reference frame.
  Json paths = Json::array();
  const int np = static_cast<int>(scene.positions.size());
  for (std::size_t k = 0; k < a.pairs.size(); ++k)
    for (std::size_t t = 0; t < scene.thresholds.size(); ++t) {
      Json path;
      path["pair"] = {scene.bones[a.pairs[k].first].name(), scene.bones[a.pairs[k].second].name()};
      path["threshold_mm"] = scene.thresholds[t];
      Json pos = Json::array(), cen = Json::array(), area = Json::array();
      for (int p = 0; p < np; ++p) {
        const PairResult& r = a.at(p, static_cast<int>(k));
        pos.push_back(scene.positions[p]);
        cen.push_back(r.contacts[t].area > 0 ? vec(r.centroidsInA[t]) : Json(nullptr));
        area.push_back(r.contacts[t].area);
      }
      path["positions"] = pos;
      path["centroids_in_a"] = cen;
      path["areas_mm2"] = area;
      paths.push_back(path);
    }
  j["contact_paths"] = paths;
  j["timing"] = {{"pair_search_seconds", a.pairSearchSeconds},
                 {"analysis_seconds", a.seconds},
                 {"samples", a.samples},
                 {"samples_within_cutoff", a.nearSamples}};
  return j.dump(2) + "\n";
}

std::string resultsCsv(const Scene& scene, const SceneAnalysis& a) {
  std::ostringstream os;
  os << "position,bone_a,bone_b,min_distance_mm,interpenetrating";
  for (double t : scene.thresholds) {
    const std::string T = csvNumber(t);
    os << ",area_" << T << "_mm2,centroid_" << T << "_x,centroid_" << T << "_y,centroid_" << T << "_z";
  }
  if (scene.targetArea) os << ",threshold_for_target_mm";
  os << '\n';
  for (const PairResult& r : a.results) {
    os << scene.positions[r.position] << ',' << scene.bones[r.a].name() << ',' << scene.bones[r.b].name() << ','
       << csvNumber(r.minimum.distance) << ',' << (r.minimum.interpenetrating ? 1 : 0);
    for (const ContactRegion& c : r.contacts) {
      os << ',' << csvNumber(c.area);
      for (int k = 0; k < 3; ++k) os << ',' << (c.area > 0 ? csvNumber(c.centroid[k]) : "");
    }
    if (scene.targetArea) os << ',' << (r.targetThreshold ? csvNumber(*r.targetThreshold) : "");
    os << '\n';
  }
  return os.str();
}

PolygonMesh resultMesh(const Scene& scene, const SceneAnalysis& a, const PairResult& r) {
  if (!r.map) CARPUS_THROW_INPUT("result mesh: the analysis kept no distance maps (AnalysisOptions::keepMaps)");
  (void)a;
  const DistanceMap m = expandMap(scene, r);
  PolygonMesh mesh;
  mesh.vertices = m.points;
  mesh.normals = m.normals;
  const Eigen::MatrixX3i& F = scene.bones[r.a].triangles();
  mesh.faces.reserve(static_cast<std::size_t>(F.rows()));
  for (Eigen::Index f = 0; f < F.rows(); ++f) mesh.faces.push_back({F(f, 0), F(f, 1), F(f, 2)});
  const Eigen::Index n = m.distance.size();
  Eigen::VectorXd d(n), far(n), inside(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    far[i] = std::isfinite(m.distance[i]) ? 0 : 1;
    d[i] = std::isfinite(m.distance[i]) ? m.distance[i] : m.maxDistance;
    inside[i] = m.distance[i] < 0 ? 1 : 0;
  }
  mesh.scalars.push_back({"distance_mm", d});
  mesh.scalars.push_back({"far", far});
  mesh.scalars.push_back({"inside", inside});
  if (m.normalDistance.size() == n) {
    Eigen::VectorXd nd = m.normalDistance.unaryExpr([&](double x) { return std::isfinite(x) ? x : m.maxDistance; });
    mesh.scalars.push_back({"normal_distance_mm", nd});
  }
  return mesh;
}

std::vector<std::string> writeReport(const std::string& dir, const Scene& scene, const SceneAnalysis& a,
                                     const ReportOptions& options) {
  namespace fs = std::filesystem;
  // Compute everything first.
  const std::string json = resultsJson(scene, a), csv = resultsCsv(scene, a);
  struct MeshOut {
    std::string stem;
    PolygonMesh mesh;
    Image picture;
  };
  std::vector<MeshOut> outs;
  if (options.meshes || options.pictures) {
    for (const PairResult& r : a.results) {
      if (!r.map) continue;
      MeshOut o;
      o.stem = fileStem(scene, r);
      o.mesh = resultMesh(scene, a, r);
      if (options.pictures) {
        RenderOptions ro;
        ro.width = options.pictureWidth;
        ro.height = options.pictureHeight;
        ro.lo = 0;
        ro.hi = options.pictureRange;
        ro.isoValues = scene.thresholds;
        ro.title = scene.positions[r.position] + ": " + scene.bones[r.a].name() + " to " + scene.bones[r.b].name();
        // Look at bone a from bone b's side: along the closest pair, or from a's centre outwards.
        Eigen::Vector3d view = r.minimum.onA - r.minimum.onB;
        if (!std::isfinite(r.minimum.distance) || view.norm() < 1e-9) {
          const Eigen::Vector3d ca = o.mesh.vertices.colwise().mean().transpose();
          const Eigen::Vector3d cb = scene.poses[r.position][r.b].apply(scene.bones[r.b].samples().colwise().mean().transpose());
          view = ca - cb;
        }
        if (r.minimum.interpenetrating) view = -view;
        if (view.norm() < 1e-9) view = -Eigen::Vector3d::UnitZ();
        view.normalize();
        Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
        if (std::abs(up.dot(view)) > 0.95) up = Eigen::Vector3d::UnitY();
        ro.viewDirection = view;
        ro.up = up;
        const Eigen::VectorXd values = o.mesh.scalars[0].values;
        o.picture = renderDistanceMap(o.mesh.vertices, scene.bones[r.a].triangles(), values, ro);
      }
      outs.push_back(std::move(o));
    }
  }
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec || !fs::is_directory(dir)) CARPUS_THROW_INPUT(dir, ": cannot create the output folder: ", ec.message());
  std::vector<std::string> written;
  const std::string jsonPath = (fs::path(dir) / "results.json").string(), csvPath = (fs::path(dir) / "results.csv").string();
  writeFileAtomically(jsonPath, [&](std::ostream& os) { os << json; });
  written.push_back(jsonPath);
  writeFileAtomically(csvPath, [&](std::ostream& os) { os << csv; });
  written.push_back(csvPath);
  if (!outs.empty()) {
    if (options.meshes) fs::create_directories(fs::path(dir) / "maps", ec);
    if (options.pictures) fs::create_directories(fs::path(dir) / "pictures", ec);
    if (ec) CARPUS_THROW_INPUT(dir, ": cannot create the maps/pictures folders: ", ec.message());
  }
  for (const MeshOut& o : outs) {
    if (options.meshes) {
      for (const char* ext : {".ply", ".vtk"}) {
        const std::string p = (fs::path(dir) / "maps" / (o.stem + ext)).string();
        writeMesh(p, o.mesh);
        written.push_back(p);
      }
    }
    if (options.pictures) {
      const std::string p = (fs::path(dir) / "pictures" / (o.stem + ".png")).string();
      writePng(p, o.picture);
      written.push_back(p);
    }
  }
  return written;
}

}  // namespace carpus::analysis
