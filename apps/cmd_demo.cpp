// carpus demo [-o DIR]: the main job on embedded data. A phantom wrist (15 smooth bones: radius,
// ulna, the 8 carpals, 5 metacarpal bases) moves through ~10 positions (flexion-extension, radial-
// ulnar deviation, dart thrower); every bone is sampled CT-style in every position; then the whole
// pipeline runs as on real data: fit each bone in the neutral scan, register every fitted bone to
// its points in every other scan, compute kinematics (helical axes of each carpal relative to the
// radius, wrist angles) and the joint-space analysis (distance maps, contact regions) for every
// articulating pair in every position. Recovered poses are checked against the phantom's truth.
// Outputs: docs/cli.md ("demo"); a short summary on stdout, summary.json and report.html in DIR.
#include <tbb/parallel_for.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>

#include "carpus/analysis/batch.h"
#include "carpus/analysis/report.h"
#include "carpus/fit/fit.h"
#include "carpus/fit/wrist_phantom.h"
#include "carpus/kinematics/cardan.h"
#include "carpus/kinematics/helical_axis.h"
#include "carpus/kinematics/pose_io.h"
#include "carpus/kinematics/registration.h"
#include "carpus/surface/atomic_file.h"
#include "carpus/surface/error.h"
#include "carpus/surface/point_cloud_io.h"
#include "carpus/surface/polyhedron.h"
#include "carpus/surface/surface_io.h"
#include "commands.h"

namespace carpus::cli {
namespace {

using kinematics::RigidTransform;
using Clock = std::chrono::steady_clock;

struct DemoArgs {
  std::string output = "carpus-demo";
  int positions = 10;
  double contourSpacing = 0.3;
  double noise = 0.02;
  int resolution = 8;
  int threads = 0;
  bool pictures = true;
  bool quiet = false;
};

double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// The wrist databases' short bone names (Motion files).
std::string shortName(const std::string& phantomName) {
  static const std::map<std::string, std::string> names{
      {"radius", "rad"},   {"ulna", "uln"},     {"scaphoid", "sca"}, {"lunate", "lun"},    {"triquetrum", "trq"},
      {"pisiform", "pis"}, {"trapezoid", "tpd"}, {"trapezium", "tpm"}, {"capitate", "cap"}, {"hamate", "ham"}};
  const auto it = names.find(phantomName);
  return it == names.end() ? phantomName : it->second;
}

RigidTransform fromIsometry(const Eigen::Isometry3d& T) {
  RigidTransform r;
  r.rotation = T.linear();
  r.translation = T.translation();
  return r;
}

nlohmann::json vec(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

void makeFolder(const std::filesystem::path& folder) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::is_directory(folder, ec)) return;
  if (fs::exists(folder, ec)) CARPUS_THROW_INPUT(folder.string(), ": cannot write the demo there: not a folder");
  fs::create_directories(folder, ec);
  if (ec) CARPUS_THROW_INPUT(folder.string(), ": cannot create the folder: ", ec.message());
}

template <class F>
void parallelFor(int n, F&& body) {
  tbb::parallel_for(0, n, [&](int i) { body(i); });
}

std::string fmt(double x, int digits = 3) {
  std::ostringstream os;
  os << std::fixed << std::setprecision(digits) << x;
  return os.str();
}

std::string htmlEscape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '<') o += "&lt;";
    else if (c == '>') o += "&gt;";
    else if (c == '&') o += "&amp;";
    else o += c;
  }
  return o;
}

int runDemo(const DemoArgs& a) {
  namespace fs = std::filesystem;
  const auto tStart = Clock::now();
  checkOutputFolder(a.output);
  auto say = [&](const std::string& line) {
    if (!a.quiet) std::cerr << "carpus demo: " << line << std::endl;
  };
  nlohmann::json timing;

  // 1. Phantom wrist and CT-style scans of every bone in every position.
  auto t0 = Clock::now();
  fit::WristPhantomOptions wo;
  wo.positions = a.positions;
  const fit::WristPhantom wrist = fit::makeWristPhantom(wo);
  const int nb = wrist.nBones(), np = wrist.nPositions();
  std::vector<std::string> names(nb), positions(np);
  for (int b = 0; b < nb; ++b) names[b] = shortName(wrist.bones[b].name);
  for (int p = 0; p < np; ++p) positions[p] = wrist.positions[p].name;
  std::vector<fit::CtSampling> scans(static_cast<std::size_t>(nb * np));
  parallelFor(nb * np, [&](int k) {
    const int b = k % nb, p = k / nb;
    fit::CtOptions o;
    o.sliceSpacing = 1.0;
    o.contourSpacing = a.contourSpacing;
    o.contourGrid = 0.15;
    o.noiseSigma = a.noise;
    o.seed = 1000 + static_cast<std::uint64_t>(p);  // one scan per position: shared slice planes
    o.sliceOffset = 0.37;
    scans[k] = fit::sampleWristBone(wrist, b, p, o);
  });
  long long nPoints = 0;
  for (const auto& s : scans) nPoints += s.points.rows();
  timing["scans_seconds"] = since(t0);
  say(std::to_string(nb) + " bones x " + std::to_string(np) + " positions sampled CT-style (" + std::to_string(nPoints) +
      " points, slices 1 mm apart, " + fmt(a.contourSpacing, 2) + " mm along contours, noise " + fmt(a.noise, 3) +
      " mm) in " + fmt(since(t0), 1) + " s");

  // 2. Fit every bone in the neutral scan (its generator placed by the fit's own alignment).
  t0 = Clock::now();
  std::vector<std::optional<ManifoldSurface>> surfaces(nb);
  std::vector<std::optional<fit::FitResult>> fitResults(nb);
  std::atomic<int> fitsDone{0};
  std::mutex sayMutex;
  parallelFor(nb, [&](int b) {
    PolygonMesh g = fit::phantomGenerator(wrist.bones[b].shape);
    const Polyhedron generator = Polyhedron::fromMesh(g, names[b] + " generator");
    fit::FitOptions fo;
    fo.threads = 1;
    fitResults[b] = fit::fitSurface(scans[b].points, generator, fo);
    surfaces[b] = fitResults[b]->surface;
    const fit::FitResult& f = *fitResults[b];
    const int done = ++fitsDone;
    std::lock_guard<std::mutex> lock(sayMutex);
    say("fit " + std::to_string(done) + "/" + std::to_string(nb) + " " + names[b] + ": rms " +
        fmt(f.final.rmsMm, 4) + " mm, max " + fmt(f.final.maxMm, 3) + " mm, " + fmt(f.seconds, 2) + " s");
  });
  std::vector<fit::LevelReport> fits(nb);
  std::vector<double> fitSeconds(nb);
  std::vector<Status> fitStatus(nb);
  for (int b = 0; b < nb; ++b) {
    fits[b] = fitResults[b]->final;
    fitSeconds[b] = fitResults[b]->seconds;
    fitStatus[b] = fitResults[b]->status;
  }
  fitResults.clear();
  timing["fit_seconds"] = since(t0);

  // 3. Register every fitted bone to its points in every other position.
  t0 = Clock::now();
  std::vector<std::unique_ptr<SurfaceQuery>> queries(nb);
  parallelFor(nb, [&](int b) { queries[b] = std::make_unique<SurfaceQuery>(*surfaces[b]); });
  std::vector<RigidTransform> poses(static_cast<std::size_t>(nb * np));
  std::vector<kinematics::RegistrationResult> regs(static_cast<std::size_t>(nb * np));
  parallelFor(nb * (np - 1), [&](int k) {
    const int b = k % nb, p = 1 + k / nb;
    kinematics::RegistrationOptions ro;
    ro.threads = 1;
    regs[p * nb + b] = kinematics::registerSurface(*queries[b], scans[p * nb + b].points, ro);
  });
  // Near-symmetric bones (lunate, pisiform, metacarpal bases) fit their points equally well in
  // several poses, so the multi-start's best RMS does not decide. Second pass: restart each bone
  // from the neutral pose and from the poses of its articulating neighbours; among the solutions
  // within the noise of the best RMS keep the one with the smallest rotation from the neutral scan
  // (wrist positions turn no bone by more than ~60 degrees; the alternatives are half turns).
  std::vector<std::vector<int>> neighbours(static_cast<std::size_t>(nb));
  for (const auto& [i, j] : wrist.articulations) {
    neighbours[i].push_back(j);
    neighbours[j].push_back(i);
  }
  std::atomic<int> reseeded{0};
  parallelFor(nb * (np - 1), [&](int k) {
    const int b = k % nb, p = 1 + k / nb;
    std::vector<kinematics::RegistrationResult> candidates{regs[p * nb + b]};
    kinematics::RegistrationOptions ro;
    ro.threads = 1;
    ro.initialTransform = RigidTransform();  // the neutral pose
    candidates.push_back(kinematics::registerSurface(*queries[b], scans[p * nb + b].points, ro));
    for (int j : neighbours[b]) {
      ro.initialTransform = regs[p * nb + j].transform;
      candidates.push_back(kinematics::registerSurface(*queries[b], scans[p * nb + b].points, ro));
    }
    double best = std::numeric_limits<double>::infinity();
    for (const auto& c : candidates) best = std::min(best, c.rmsMm);
    const double tie = std::max(1.1 * best, best + 0.005);
    // Prior: the smallest rotation from the neutral scan among the equally good solutions.
    auto spread = [&](const RigidTransform& T) { return T.rotationAngle(); };
    int chosen = 0;
    double chosenSpread = std::numeric_limits<double>::infinity();
    for (std::size_t c = 0; c < candidates.size(); ++c) {
      if (candidates[c].rmsMm > tie) continue;
      const double sp = spread(candidates[c].transform);
      if (sp < chosenSpread - 1e-9) {
        chosenSpread = sp;
        chosen = static_cast<int>(c);
      }
    }
    if (chosen != 0) ++reseeded;
    poses[p * nb + b] = candidates[chosen].transform;
    regs[p * nb + b].transform = candidates[chosen].transform;
    regs[p * nb + b].rmsMm = candidates[chosen].rmsMm;
    regs[p * nb + b].status = candidates[chosen].status;
    regs[p * nb + b].rotationSigmaDeg = candidates[chosen].rotationSigmaDeg;
  });
  timing["registration_seconds"] = since(t0);

  // Pose errors against the phantom's true motion (rotation angle of T_true^-1 T, and the
  // displacement error at the bone's centroid).
  nlohmann::json poseErrors = nlohmann::json::array();
  double maxRot = 0, maxTrans = 0;
  std::string worstRot, worstTrans;
  for (int p = 1; p < np; ++p)
    for (int b = 0; b < nb; ++b) {
      const RigidTransform truth = fromIsometry(wrist.positions[p].motion[b]);
      const RigidTransform& T = poses[p * nb + b];
      const double rot = kinematics::radToDeg((truth.inverse() * T).rotationAngle());
      const Eigen::Vector3d c = scans[b].points.colwise().mean().transpose();
      const double trans = (T.apply(c) - truth.apply(c)).norm();
      if (rot > maxRot) {
        maxRot = rot;
        worstRot = names[b] + " in " + positions[p];
      }
      if (trans > maxTrans) {
        maxTrans = trans;
        worstTrans = names[b] + " in " + positions[p];
      }
      poseErrors.push_back({{"position", positions[p]}, {"bone", names[b]}, {"rotation_deg", rot},
                            {"translation_mm", trans}, {"rms_mm", regs[p * nb + b].rmsMm},
                            {"rotation_sigma_deg", regs[p * nb + b].rotationSigmaDeg},
                            {"status", toString(regs[p * nb + b].status)}});
    }
  say("registered " + std::to_string(nb * (np - 1)) + " bone scans (" + std::to_string(reseeded.load()) +
      " decided by the smallest-rotation prior) in " + fmt(since(t0), 1) +
      " s: largest errors against the phantom's motion " + fmt(maxRot, 3) + " deg (" + worstRot + "), " +
      fmt(maxTrans, 3) + " mm (" + worstTrans + ")");

  // 4. Kinematics: helical axis of every carpal relative to the radius, neutral -> position, and
  // wrist angles of the capitate in the ISB radius frame (X volar, Y proximal, Z radial).
  t0 = Clock::now();
  const int iRad = wrist.boneIndex("radius"), iCap = wrist.boneIndex("capitate");
  const std::vector<std::string> carpals{"scaphoid", "lunate", "triquetrum", "pisiform",
                                         "trapezium", "trapezoid", "capitate", "hamate"};
  RigidTransform radiusFrame;
  radiusFrame.rotation.col(0) = -Eigen::Vector3d::UnitY();
  radiusFrame.rotation.col(1) = -Eigen::Vector3d::UnitZ();
  radiusFrame.rotation.col(2) = Eigen::Vector3d::UnitX();
  radiusFrame.translation = Eigen::Vector3d::Zero();
  nlohmann::json kin = nlohmann::json::array();
  for (int p = 1; p < np; ++p) {
    nlohmann::json pos;
    pos["position"] = positions[p];
    pos["phantom_flexion_deg"] = wrist.positions[p].flexionDeg;
    pos["phantom_radial_deviation_deg"] = wrist.positions[p].radialDeviationDeg;
    const auto angles = kinematics::wristAngles(poses[p * nb + iRad], poses[p * nb + iCap], radiusFrame, radiusFrame);
    pos["capitate_angles_deg"] = {{"flexion", kinematics::radToDeg(angles.flexion)},
                                  {"deviation", kinematics::radToDeg(angles.deviation)},
                                  {"axial_rotation", kinematics::radToDeg(angles.axialRotation)}};
    nlohmann::json axes = nlohmann::json::array();
    for (const std::string& c : carpals) {
      const int b = wrist.boneIndex(c);
      const RigidTransform rel = kinematics::relativePose(poses[p * nb + iRad], poses[p * nb + b]);
      const RigidTransform relTrue = kinematics::relativePose(fromIsometry(wrist.positions[p].motion[iRad]),
                                                              fromIsometry(wrist.positions[p].motion[b]));
      const auto h = kinematics::helicalAxis(rel), ht = kinematics::helicalAxis(relTrue);
      const Eigen::Vector3d centroid = scans[b].points.colwise().mean().transpose();
      nlohmann::json e{{"bone", names[b]},
                       {"angle_deg", h.angleDegrees()},
                       {"true_angle_deg", ht.angleDegrees()},
                       {"axis", vec(h.axis)},
                       {"translation_mm", h.translation},
                       {"axis_defined", h.axisDefined}};
      if (h.axisDefined) e["point_near_centroid"] = vec(kinematics::axisPointNear(h, centroid));
      axes.push_back(e);
    }
    pos["helical_axes_relative_to_radius"] = axes;
    kin.push_back(pos);
  }
  timing["kinematics_seconds"] = since(t0);

  // 5. Joint-space analysis of every articulating pair in every position, on the fitted surfaces in
  // the recovered poses.
  t0 = Clock::now();
  analysis::Scene scene;
  analysis::BoneOptions bo;
  bo.resolution = a.resolution;
  {
    std::vector<std::optional<analysis::Bone>> bones(static_cast<std::size_t>(nb));
    parallelFor(nb, [&](int b) { bones[b] = analysis::Bone::fromSurface(names[b], *surfaces[b], bo); });
    for (auto& b : bones) scene.bones.push_back(std::move(*b));
  }
  scene.positions = positions;
  scene.poses.assign(static_cast<std::size_t>(np), std::vector<RigidTransform>(static_cast<std::size_t>(nb)));
  for (int p = 1; p < np; ++p)
    for (int b = 0; b < nb; ++b) scene.poses[p][b] = poses[p * nb + b];
  scene.pairs = wrist.articulations;
  scene.thresholds = {1.0, 2.0};
  scene.targetArea = 10.0;
  timing["analysis_setup_seconds"] = since(t0);
  t0 = Clock::now();
  analysis::AnalysisOptions ao;
  ao.threads = a.threads;
  const analysis::SceneAnalysis result = analysis::analyzeScene(scene, ao);
  timing["analysis_seconds"] = result.seconds;
  say(std::to_string(result.pairs.size()) + " articulating pairs x " + std::to_string(np) + " positions analysed in " +
      fmt(result.seconds, 2) + " s (" + std::to_string(result.samples) + " exact distance samples)");

  // 6. Outputs: everything above is computed; now write.
  t0 = Clock::now();
  const fs::path dir(a.output);
  makeFolder(dir);
  makeFolder(dir / "bones");
  makeFolder(dir / "scans");
  beginOutputWrites(a.output, "summary.json");  // a folder without summary.json holds an unfinished run
  analysis::ReportOptions rep;
  rep.pictures = a.pictures;
  const auto files = analysis::writeReport(a.output, scene, result, rep);
  // Fitted bones, generators' fits, scans, poses (carpus JSON and Motion files), and a scene file
  // that `carpus analyze` reads to repeat the analysis.
  nlohmann::ordered_json sceneJson;
  sceneJson["bones"] = nlohmann::ordered_json::object();
  for (int b = 0; b < nb; ++b) {
    const std::string file = "bones/" + names[b] + ".surface";
    writeSurface((dir / file).string(), *surfaces[b]);
    sceneJson["bones"][names[b]] = {{"surface", file}};
  }
  for (int p = 0; p < np; ++p) {
    makeFolder(dir / "scans" / positions[p]);
    for (int b = 0; b < nb; ++b)
      writePointCloud((dir / "scans" / positions[p] / (names[b] + ".xyz")).string(), scans[p * nb + b].points);
  }
  kinematics::PoseSeries series(positions[0]);
  for (int p = 1; p < np; ++p)
    for (int b = 0; b < nb; ++b) series.setPose(names[b], positions[p], poses[p * nb + b]);
  kinematics::writePosesJson((dir / "poses.json").string(), series);
  sceneJson["positions"] = nlohmann::ordered_json::object();
  sceneJson["positions"][positions[0]] = nlohmann::ordered_json::object();
  for (int p = 1; p < np; ++p) {
    const std::string motion = "Motion_" + positions[p] + ".dat";
    kinematics::writeMotionFile((dir / motion).string(), series, positions[p]);
    sceneJson["positions"][positions[p]] = {{"motion", motion}};
  }
  nlohmann::json pairs = nlohmann::json::array();
  for (const auto& [i, j] : scene.pairs) pairs.push_back({names[i], names[j]});
  sceneJson["pairs"] = pairs;
  sceneJson["thresholds_mm"] = scene.thresholds;
  sceneJson["target_area_mm2"] = *scene.targetArea;
  sceneJson["resolution"] = a.resolution;
  writeFileAtomically((dir / "scene.json").string(), [&](std::ostream& os) { os << sceneJson.dump(2) << '\n'; });

  nlohmann::json summary = nlohmann::json::parse(analysis::resultsJson(scene, result));
  nlohmann::json fitsJson = nlohmann::json::array();
  for (int b = 0; b < nb; ++b)
    fitsJson.push_back({{"bone", names[b]}, {"phantom", wrist.bones[b].name}, {"points", scans[b].points.rows()},
                        {"rms_mm", fits[b].rmsMm}, {"mean_mm", fits[b].meanMm},
                        {"p95_mm", fits[b].p95Mm}, {"max_mm", fits[b].maxMm},
                        {"seconds", fitSeconds[b]}, {"status", toString(fitStatus[b])},
                        {"noise_floor_mm", scans[b].noiseFloor}});
  summary["fits"] = fitsJson;
  summary["pose_errors"] = {{"max_rotation_deg", maxRot}, {"max_translation_mm", maxTrans},
                            {"worst_rotation", worstRot}, {"worst_translation", worstTrans},
                            {"translation_measured_at", "bone centroid"}, {"per_bone", poseErrors}};
  summary["kinematics"] = kin;
  timing["write_seconds"] = since(t0);
  timing["total_seconds"] = since(tStart);
  summary["timing"] = timing;
  summary["phantom"] = {{"bones", nb}, {"positions", np}, {"points", nPoints}, {"contour_spacing_mm", a.contourSpacing},
                        {"noise_mm", a.noise}, {"slice_spacing_mm", 1.0}};

  // report.html: tables and pictures.
  std::ostringstream html;
  html << "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>carpus demo: phantom wrist</title>\n"
       << "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;margin:1em 0}"
       << "td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}th{background:#eee}"
       << "img{width:320px;margin:2px}</style></head><body>\n"
       << "<h1>carpus demo: phantom wrist</h1>\n<p>" << nb << " bones, " << np << " positions, " << nPoints
       << " CT-style points. Total " << fmt(since(tStart), 1) << " s.</p>\n";
  html << "<h2>Recovered poses</h2><p>Largest error against the phantom's true motion: rotation " << fmt(maxRot, 3)
       << "&deg; (" << htmlEscape(worstRot) << "), translation " << fmt(maxTrans, 3) << " mm (" << htmlEscape(worstTrans)
       << ").</p>\n<h2>Fits (neutral scan)</h2><table><tr><th>bone</th><th>points</th><th>mean mm</th><th>rms mm</th>"
       << "<th>max mm</th><th>s</th></tr>\n";
  for (int b = 0; b < nb; ++b)
    html << "<tr><td>" << names[b] << "</td><td>" << scans[b].points.rows() << "</td><td>" << fmt(fits[b].meanMm, 4)
         << "</td><td>" << fmt(fits[b].rmsMm, 4) << "</td><td>" << fmt(fits[b].maxMm, 3) << "</td><td>"
         << fmt(fitSeconds[b], 2) << "</td></tr>\n";
  html << "</table>\n<h2>Helical axes relative to the radius (neutral &rarr; position), degrees</h2><table><tr><th>position</th>";
  for (const std::string& c : carpals) html << "<th>" << shortName(c) << "</th>";
  html << "</tr>\n";
  for (const auto& pos : kin) {
    html << "<tr><td>" << pos["position"].get<std::string>() << "</td>";
    for (const auto& e : pos["helical_axes_relative_to_radius"]) html << "<td>" << fmt(e["angle_deg"].get<double>(), 2) << "</td>";
    html << "</tr>\n";
  }
  html << "</table>\n<h2>Joint space</h2><table><tr><th>position</th><th>pair</th><th>min distance mm</th>";
  for (double t : scene.thresholds) html << "<th>area &lt; " << fmt(t, 1) << " mm, mm&sup2;</th>";
  html << "</tr>\n";
  for (const auto& r : result.results) {
    html << "<tr><td>" << positions[r.position] << "</td><td>" << names[r.a] << "&ndash;" << names[r.b] << "</td><td>"
         << (std::isfinite(r.minimum.distance) ? fmt(r.minimum.distance, 3) : std::string("&gt; cut-off")) << "</td>";
    for (const auto& c : r.contacts) html << "<td>" << fmt(c.area, 2) << "</td>";
    html << "</tr>\n";
  }
  html << "</table>\n";
  if (a.pictures) {
    html << "<h2>Distance maps (first bone of each pair; 0-3 mm, iso-lines at the thresholds)</h2>\n";
    for (int p = 0; p < np; ++p) {
      html << "<h3>" << positions[p] << "</h3><div>";
      for (const auto& r : result.results)
        if (r.position == p) {
          std::string stem = positions[p] + "_" + names[r.a] + "_" + names[r.b];
          html << "<img src=\"pictures/" << stem << ".png\" alt=\"" << stem << "\">";
        }
      html << "</div>\n";
    }
  }
  html << "</body></html>\n";
  writeFileAtomically((dir / "report.html").string(), [&](std::ostream& os) { os << html.str(); });
  // summary.json last: the completion marker (docs/reliability.md, "Outputs and interrupted runs").
  writeFileAtomically((dir / "summary.json").string(), [&](std::ostream& os) { os << summary.dump(2) << '\n'; });

  // Short summary.
  double minGap = std::numeric_limits<double>::infinity(), maxArea = 0;
  std::string minGapAt, maxAreaAt;
  for (const auto& r : result.results) {
    if (r.minimum.distance < minGap) {
      minGap = r.minimum.distance;
      minGapAt = names[r.a] + "-" + names[r.b] + " in " + positions[r.position];
    }
    if (r.contacts.back().area > maxArea) {
      maxArea = r.contacts.back().area;
      maxAreaAt = names[r.a] + "-" + names[r.b] + " in " + positions[r.position];
    }
  }
  double maxFitRms = 0;
  for (const auto& f : fits) maxFitRms = std::max(maxFitRms, f.rmsMm);
  std::cout << "carpus demo: phantom wrist, " << nb << " bones, " << np << " positions, " << nPoints << " CT-style points\n"
            << "  fit:          15 bones in the neutral scan, largest RMS " << fmt(maxFitRms, 4) << " mm ("
            << fmt(timing["fit_seconds"].get<double>(), 1) << " s)\n"
            << "  registration: " << nb * (np - 1) << " bone scans, largest pose error " << fmt(maxRot, 3) << " deg, "
            << fmt(maxTrans, 3) << " mm against the phantom's motion ("
            << fmt(timing["registration_seconds"].get<double>(), 1) << " s)\n"
            << "  joint space:  " << result.pairs.size() << " pairs x " << np << " positions, narrowest "
            << fmt(minGap, 3) << " mm (" << minGapAt << "), largest contact area within "
            << fmt(scene.thresholds.back(), 0) << " mm " << fmt(maxArea, 1) << " mm^2 (" << maxAreaAt << ") ("
            << fmt(result.seconds, 2) << " s)\n"
            << "  wrote:        " << (dir / "summary.json").string() << ", " << (dir / "report.html").string() << " and "
            << files.size() << " result files; repeat the analysis with: carpus analyze "
            << (dir / "scene.json").string() << " -o OUT\n"
            << "  total:        " << fmt(since(tStart), 1) << " s\n";
  return 0;
}

CommandRunner setupDemo(CLI::App& app) {
  auto a = std::make_shared<DemoArgs>();
  app.add_option("-o,--output", a->output, "Folder for the demo's outputs (created if missing)")
      ->type_name("DIR")
      ->capture_default_str();
  app.add_option("--positions", a->positions, "Wrist positions (1..10; neutral first)")
      ->check(CLI::Range(2, 10))
      ->capture_default_str();
  app.add_option("--spacing-mm", a->contourSpacing, "Point spacing along the CT contours, mm")
      ->check(CLI::Range(0.05, 2.0))
      ->capture_default_str();
  app.add_option("--noise-mm", a->noise, "Gaussian noise of the CT points, mm")->check(CLI::Range(0.0, 0.5))->capture_default_str();
  app.add_option("-r,--resolution", a->resolution, "Analysis samples: tessellation cells per quad side")
      ->check(CLI::Range(1, 64))
      ->capture_default_str();
  app.add_option("--threads", a->threads, "Threads of the analysis (0 = all cores)")->check(CLI::Range(0, 1024));
  app.add_flag("--no-pictures", [a](std::int64_t) { a->pictures = false; }, "Do not render the PNG pictures");
  app.add_flag("-q,--quiet", a->quiet, "No progress lines");
  app.footer("Writes DIR/summary.json, DIR/report.html, results.json/.csv, maps/ (PLY, VTK), pictures/ (PNG), "
             "bones/ (fitted surfaces), scans/ (points per position), poses.json, Motion files and scene.json.");
  return [a] { return runDemo(*a); };
}

}  // namespace

CARPUS_REGISTER_COMMAND("demo", "The main job: phantom wrist -> fit, registration, kinematics, joint space", 1,
                        setupDemo);

}  // namespace carpus::cli
