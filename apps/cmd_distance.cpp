// carpus distance SURFACE POINTS [-o OUT.csv] [--threads N] [--exact]: smooth closest points of a point set.
#include <chrono>
#include <cmath>
#include <memory>

#include "carpus/surface/atomic_file.h"
#include "carpus/surface/closest_point.h"
#include "carpus/surface/point_cloud_io.h"
#include "carpus/surface/surface_io.h"
#include "commands.h"

namespace carpus::cli {
namespace {

struct DistanceArgs {
  std::string surface, points, output;
  int threads = 0;
  int resolution = 4;
  bool exact = false;
};

int runDistance(const DistanceArgs& a) {
  if (!a.output.empty()) checkOutputPath(a.output);
  const ManifoldSurface S = readSurface(a.surface);
  const Eigen::MatrixX3d X = readPointCloud(a.points);
  if (X.rows() == 0) throw InvalidInput(a.points + ": no points");
  for (Eigen::Index i = 0; i < X.rows(); ++i)
    if (beyondQueryRange(X.row(i)))
      CARPUS_THROW_INPUT(a.points, ": point ", i, " (", X(i, 0), ", ", X(i, 1), ", ", X(i, 2),
                         ") has a coordinate beyond 1e150 mm, where squared distances overflow");
  SurfaceQueryOptions qo;
  qo.resolution = a.resolution;
  qo.exact = a.exact;
  const SurfaceQuery Q(S, qo);
  const auto t0 = std::chrono::steady_clock::now();
  const std::vector<ClosestPoint> cp = Q.closestPoints(X, a.threads);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  double sum = 0, worst = 0;
  int notConverged = 0;
  for (const ClosestPoint& c : cp) {
    sum += std::abs(c.signedDistance);
    worst = std::max(worst, std::abs(c.signedDistance));
    notConverged += c.status != Status::Success;
  }
  if (!a.output.empty()) {
    writeFileAtomically(a.output, [&](std::ostream& os) {
      os.precision(17);
      os << "i,signed_mm,quad,s,t,x,y,z,nx,ny,nz\n";
      for (std::size_t i = 0; i < cp.size(); ++i) {
        const ClosestPoint& c = cp[i];
        os << i << ',' << c.signedDistance << ',' << c.foot.quad << ',' << c.foot.s << ',' << c.foot.t << ','
           << c.position.x() << ',' << c.position.y() << ',' << c.position.z() << ',' << c.normal.x() << ','
           << c.normal.y() << ',' << c.normal.z() << '\n';
      }
    });
  }
  nlohmann::json j;
  j["surface"] = a.surface;
  j["points"] = a.points;
  if (!a.output.empty()) j["output"] = a.output;
  j["count"] = cp.size();
  j["mean_abs_mm"] = sum / static_cast<double>(cp.size());
  j["max_abs_mm"] = worst;
  j["not_converged"] = notConverged;
  j["seconds"] = seconds;
  j["queries_per_second"] = seconds > 0 ? static_cast<double>(cp.size()) / seconds : 0.0;
  j["tessellation_error_mm"] = Q.tessellationError();
  j["exact"] = a.exact;
  printJson(j);
  return 0;
}

CommandRunner setupDistance(CLI::App& app) {
  auto a = std::make_shared<DistanceArgs>();
  app.add_option("surface", a->surface, "Surface file (.surface)")->required()->type_name("SURFACE");
  app.add_option("points", a->points, "Points: .xyz/.csv/.pts/.txt text or any mesh file (its vertices)")
      ->required()
      ->type_name("POINTS");
  app.add_option("-o,--output", a->output, "CSV with i,signed_mm,quad,s,t,x,y,z,nx,ny,nz per point")->type_name("OUT.csv");
  app.add_option("--threads", a->threads, "Threads (0 = all cores); results do not depend on it")
      ->check(CLI::Range(0, 1024))
      ->capture_default_str();
  app.add_option("--resolution", a->resolution, "Tessellation cells per quad side for the Embree index")
      ->check(CLI::Range(1, 64))
      ->capture_default_str();
  app.add_flag("--exact", a->exact,
               "Refine every candidate region that could hold a closer point (slower; the default takes a "
               "candidate near a refined region to be in its basin, which can miss a closer minimum where "
               "the distance is nearly flat, e.g. points near the focal surface of a concave region)");
  app.footer("Prints one line of JSON: count, mean_abs_mm, max_abs_mm, not_converged, seconds (query phase), "
             "queries_per_second, tessellation_error_mm.");
  return [a] { return runDistance(*a); };
}

}  // namespace

CARPUS_REGISTER_COMMAND("distance", "Signed distances and closest points of a point set to a surface", 30,
                        setupDistance);

}  // namespace carpus::cli
