// carpus register SURFACE POINTS [--init POSE.json] -o POSE.json: rigid pose of a bone in another scan.
#include <cmath>
#include <fstream>
#include <memory>
#include <sstream>

#include "carpus/kinematics/registration.h"
#include "carpus/surface/atomic_file.h"
#include "carpus/surface/point_cloud_io.h"
#include "carpus/surface/surface_io.h"
#include "commands.h"

namespace carpus::cli {
namespace {

struct RegisterArgs {
  std::string surface, points, init, output;
  int threads = 0;
  double trim = 0.9;
};

nlohmann::json matrixJson(const Eigen::Matrix4d& M) {
  nlohmann::json rows = nlohmann::json::array();
  for (int r = 0; r < 4; ++r) rows.push_back({M(r, 0), M(r, 1), M(r, 2), M(r, 3)});
  return rows;
}

kinematics::RigidTransform readPoseJson(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InvalidInput(path + ": cannot open pose file");
  nlohmann::json j;
  try {
    in >> j;
  } catch (const std::exception& e) {
    throw InvalidInput(path + ": not valid JSON: " + e.what());
  }
  if (!j.is_object() || !j.contains("matrix") || !j["matrix"].is_array() || j["matrix"].size() != 4)
    throw InvalidInput(path + ": expected an object with \"matrix\": 4 rows of 4 numbers (row-major)");
  Eigen::Matrix4d M;
  for (int r = 0; r < 4; ++r) {
    const auto& row = j["matrix"][r];
    if (!row.is_array() || row.size() != 4)
      throw InvalidInput(path + ": matrix row " + std::to_string(r) + " must have 4 numbers");
    for (int c = 0; c < 4; ++c) {
      if (!row[c].is_number()) throw InvalidInput(path + ": matrix row " + std::to_string(r) + " has a non-number");
      M(r, c) = row[c].get<double>();
    }
  }
  return kinematics::RigidTransform::fromMatrix4(M, path);
}

int runRegister(const RegisterArgs& a) {
  checkOutputPath(a.output);
  const ManifoldSurface S = readSurface(a.surface);
  const Eigen::MatrixX3d X = readPointCloud(a.points);
  kinematics::RegistrationOptions o;
  o.threads = a.threads;
  o.trimFraction = a.trim;
  if (!a.init.empty()) o.initialTransform = readPoseJson(a.init);
  const SurfaceQuery Q(S);
  const kinematics::RegistrationResult r = [&] {
    try {
      return kinematics::registerSurface(Q, X, o);
    } catch (const InvalidInput& e) {  // name the file: the registration's messages name only rows and options
      throw InvalidInput(a.points + ": " + e.what());
    }
  }();
  if (r.status == Status::NumericalIssue) throw InvalidInput(a.points + ": registration failed: " + r.message);
  nlohmann::json j;
  j["surface"] = a.surface;
  j["points"] = a.points;
  j["matrix"] = matrixJson(r.transform.toMatrix4());
  j["convention"] = "x_points = matrix * x_surface (4x4, row-major, mm)";
  j["rms_mm"] = r.rmsMm;
  j["mean_mm"] = r.meanMm;
  j["max_mm"] = r.maxMm;
  j["inlier_fraction"] = r.inlierFraction;
  j["iterations"] = r.iterations;
  j["status"] = toString(r.status);
  if (!r.message.empty()) j["message"] = r.message;
  j["starts_tried"] = r.startsTried;
  j["distinct_solutions"] = r.distinctSolutions;
  j["ambiguity_gap_mm"] = r.ambiguityGapMm;
  if (std::isfinite(r.rotationSigmaDeg)) {
    j["rotation_sigma_deg"] = r.rotationSigmaDeg;
    j["weakest_rotation_axis"] = {r.weakestRotationAxis.x(), r.weakestRotationAxis.y(), r.weakestRotationAxis.z()};
    j["translation_sigma_mm"] = r.translationSigmaMm;
  }
  writeFileAtomically(a.output, [&](std::ostream& os) { os << j.dump(2) << '\n'; });
  printJson(j);
  return 0;
}

CommandRunner setupRegister(CLI::App& app) {
  auto a = std::make_shared<RegisterArgs>();
  app.add_option("surface", a->surface, "Reference bone surface (.surface)")->required()->type_name("SURFACE");
  app.add_option("points", a->points, "The bone's points in the other scan (.xyz ... or a mesh)")->required()->type_name("POINTS");
  app.add_option("--init", a->init, "Initial pose (POSE.json with \"matrix\"); default: principal axes, multi-start")
      ->type_name("POSE.json");
  app.add_option("-o,--output", a->output, "Pose to write (JSON: matrix, rms_mm, iterations, status, ...)")
      ->required()
      ->type_name("POSE.json");
  app.add_option("--trim", a->trim, "Fraction of the points kept by trimmed ICP")->check(CLI::Range(0.3, 1.0))->capture_default_str();
  app.add_option("--threads", a->threads, "Threads (0 = all cores)")->check(CLI::Range(0, 1024));
  app.footer("The matrix maps the surface onto the points: x_points = M x_surface. Prints the same JSON.");
  return [a] { return runRegister(*a); };
}

}  // namespace

CARPUS_REGISTER_COMMAND("register", "Register a bone surface to its points in another scan (rigid pose)", 50,
                        setupRegister);

}  // namespace carpus::cli
