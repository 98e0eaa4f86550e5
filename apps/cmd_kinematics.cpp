// carpus kinematics POSES... --reference BONE -o table.csv: helical axes and wrist angles of every bone
// relative to a reference bone, from the reference position to every other position.
#include <filesystem>
#include <map>
#include <memory>
#include <sstream>

#include "carpus/kinematics/cardan.h"
#include "carpus/kinematics/helical_axis.h"
#include "carpus/kinematics/inertial_frame.h"
#include "carpus/kinematics/pose_io.h"
#include "carpus/surface/surface_io.h"
#include "carpus/surface/tessellation.h"
#include "carpus/surface/error.h"
#include "carpus/surface/atomic_file.h"
#include "commands.h"

namespace carpus::cli {
namespace {

struct KinematicsArgs {
  std::vector<std::string> poses;
  std::string reference = "rad", output, neutral = "neutral", side = "right";
  double minAngle = 2.0;
  std::vector<std::string> surfaces;  // BONE=PATH
};

int runKinematics(const KinematicsArgs& a) {
  checkOutputPath(a.output);
  using namespace kinematics;
  PoseSeries series(a.neutral);
  const bool json = a.poses.size() == 1 && std::filesystem::path(a.poses[0]).extension() == ".json";
  if (json) {
    series = readPosesJson(a.poses[0]);
  } else {
    PoseReadOptions ro;
    for (const std::string& file : a.poses) addMotionFile(series, file, std::filesystem::path(file).stem().string(), ro);
  }
  if (!series.hasBone(a.reference)) {
    std::string known;
    for (const auto& b : series.boneNames()) known += (known.empty() ? "" : ", ") + b;
    throw carpus::InvalidInput("unknown reference bone '" + a.reference + "'; known bones: " + known);
  }
  // Bone centroids (reference scan) from their surfaces: the axis point is moved to the plane through
  // the centroid, perpendicular to the axis.
  std::map<std::string, Eigen::Vector3d> centroids;
  for (const std::string& spec : a.surfaces) {
    const auto eq = spec.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == spec.size())
      throw UsageError("--surface expects BONE=PATH, got '" + spec + "'");
    const std::string bone = spec.substr(0, eq), path = spec.substr(eq + 1);
    if (!series.hasBone(bone)) throw carpus::InvalidInput("--surface " + spec + ": unknown bone '" + bone + "'");
    const ManifoldSurface S = readSurface(path);
    centroids[bone] = inertialProperties(tessellate(S, 4).mesh, path).centroid;
  }
  HelicalAxisOptions ho;
  ho.minAngleDegrees = a.minAngle;
  const WristSide side = a.side == "left" ? WristSide::Left : WristSide::Right;
  std::ostringstream csv;
  csv.precision(15);
  csv << "position,bone,reference,angle_deg,axis_x,axis_y,axis_z,translation_mm,point_x,point_y,point_z,"
         "axis_defined,fe_deg,rud_deg,rot_deg,gimbal_lock\n";
  int rows = 0;
  for (const std::string& position : series.positionNames()) {
    if (position == series.referencePosition()) continue;
    for (const std::string& bone : series.boneNames()) {
      if (bone == a.reference || !series.hasPose(bone, position) || !series.hasPose(a.reference, position)) continue;
      const RigidTransform T = series.relativePose(bone, a.reference, position);
      const HelicalAxis h = helicalAxis(T, ho);
      const WristAngles w = wristAngles(T.rotation, side);
      const auto centroid = centroids.find(bone);
      const Eigen::Vector3d point =
          (h.axisDefined && centroid != centroids.end()) ? axisPointNear(h, centroid->second) : h.point;
      csv << position << ',' << bone << ',' << a.reference << ',' << radToDeg(h.angle) << ',' << h.axis.x() << ','
          << h.axis.y() << ',' << h.axis.z() << ',' << h.translation << ',' << point.x() << ',' << point.y() << ','
          << point.z() << ',' << (h.axisDefined ? 1 : 0) << ',' << radToDeg(w.flexion) << ',' << radToDeg(w.deviation)
          << ',' << radToDeg(w.axialRotation) << ',' << (w.gimbalLock ? 1 : 0) << '\n';
      ++rows;
    }
  }
  const std::string text = csv.str();
  writeFileAtomically(a.output, [&](std::ostream& os) { os << text; });
  nlohmann::json j;
  j["output"] = a.output;
  j["reference"] = a.reference;
  j["reference_position"] = series.referencePosition();
  j["positions"] = series.positionNames().size();
  j["bones"] = series.boneNames().size();
  j["rows"] = rows;
  printJson(j);
  return 0;
}

CommandRunner setupKinematics(CLI::App& app) {
  auto a = std::make_shared<KinematicsArgs>();
  app.add_option("poses", a->poses,
                 "A poses JSON file (docs/kinematics.md), or one wrist-database Motion file per position "
                 "(position name = file name without extension)")
      ->required()
      ->type_name("POSES...");
  app.add_option("--reference", a->reference, "Reference bone (e.g. rad)")->capture_default_str();
  app.add_option("--neutral", a->neutral, "Name of the reference position for Motion files")->capture_default_str();
  app.add_option("-o,--output", a->output, "Table (CSV)")->required()->type_name("table.csv");
  app.add_option("--surface", a->surfaces,
                 "BONE=PATH (repeatable): the bone's reference surface; its centroid places the axis point "
                 "(otherwise the least-norm point of the axis)")
      ->type_name("BONE=PATH");
  app.add_option("--min-angle", a->minAngle, "Helical axis location undefined below this angle (degrees)")
      ->check(CLI::Range(0.0, 90.0))
      ->capture_default_str();
  app.add_option("--side", a->side, "right or left wrist (sign of deviation and axial rotation)")
      ->check(CLI::IsMember({"right", "left"}))
      ->capture_default_str();
  app.footer("One row per position and bone: the motion of the bone relative to the reference bone from the "
             "reference position, as a helical axis (angle >= 0, unit axis, translation along it, least-norm "
             "point) and ISB wrist angles (FE about z, RUD about the floating x, rotation about y of the scan "
             "axes; see docs/kinematics.md).");
  return [a] { return runKinematics(*a); };
}

}  // namespace

CARPUS_REGISTER_COMMAND("kinematics", "Helical axes and wrist angles of bones relative to a reference bone", 60,
                        setupKinematics);

}  // namespace carpus::cli
