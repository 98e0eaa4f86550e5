// carpus demo [-o DIR]: an end-to-end run on bundled data. For now: the default manifold surface of
// the bundled genus-2 generator, its tessellation and its inspection; later issues extend it into the
// full wrist demo (fit, registration, kinematics, joint-space analysis).
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <memory>
#include <sstream>

#include "carpus/surface/atomic_file.h"
#include "carpus/surface/error.h"
#include "carpus/surface/mesh_io.h"
#include "carpus/surface/polyhedron.h"
#include "carpus/surface/surface_io.h"
#include "commands.h"
#include "surface_report.h"

namespace carpus::cli {
namespace {

struct DemoArgs {
  std::string output = "carpus-demo";
  std::string generator = "genus2";
  int resolution = 8;
};

void makeFolder(const std::string& folder) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::is_directory(folder, ec)) return;
  if (fs::exists(folder, ec)) CARPUS_THROW_INPUT(folder, ": cannot write the demo there: not a folder");
  fs::create_directories(folder, ec);
  if (ec) CARPUS_THROW_INPUT(folder, ": cannot create the demo folder: ", ec.message());
}

int runDemo(const DemoArgs& a) {
  namespace fs = std::filesystem;
  const std::string generatorPath = findDataFile("generators/" + a.generator + ".obj");

  // Everything is computed before anything is written.
  const Polyhedron generator = readPolyhedron(generatorPath);
  const ManifoldSurface S = ManifoldSurface::fromGenerator(generator);
  const PolygonMesh mesh = tessellationMesh(S, a.resolution, true);
  nlohmann::json summary;
  summary["generator"] = generatorPath;
  summary.update(inspectSurface(S));
  summary["tessellation"] = {{"resolution", a.resolution}, {"vertices", mesh.nVertices()},
                             {"faces", mesh.nFaces()}};

  makeFolder(a.output);
  const fs::path dir(a.output);
  const std::string surfacePath = (dir / "surface.surface").string();
  const std::string plyPath = (dir / "tessellation.ply").string();
  const std::string vtkPath = (dir / "tessellation.vtk").string();
  const std::string summaryPath = (dir / "summary.json").string();
  writeSurface(surfacePath, S);
  writeMesh(plyPath, mesh);
  writeMesh(vtkPath, mesh);
  writeFileAtomically(summaryPath, [&](std::ostream& os) { os << summary.dump(2) << '\n'; });

  double maxJump = 0;
  for (double jump : summary["continuity_jumps"]) maxJump = std::max(maxJump, jump);
  std::ostringstream out;
  out << "carpus demo: manifold surface of " << generatorPath << "\n"
      << "  generator: " << generator.topology.nVertices() << " vertices, " << generator.topology.nFaces()
      << " faces, genus " << generator.topology.genus() << ", " << generator.topology.nBoundaryLoops()
      << " boundary loops\n"
      << "  surface:   " << S.nQuads() << " quads, " << S.nCharts() << " charts, C^"
      << (S.options().k == kSmoothInfinity ? std::string("inf") : std::to_string(S.options().k))
      << ", patch degree " << S.options().degree << ", " << S.options().grid << "x" << S.options().grid
      << " control points per chart\n"
      << std::setprecision(3)
      << "  measured:  partition of unity error "
      << summary["partition_of_unity_max_error"].get<double>() << ", largest continuity jump " << maxJump
      << " (orders 0.." << summary["continuity_max_order"].get<int>() << "), bounding box diagonal "
      << summary["bbox_diagonal_mm"].get<double>() << " mm\n"
      << "  wrote:     " << surfacePath << "\n"
      << "             " << plyPath << " and " << vtkPath << " (" << mesh.nVertices() << " vertices, "
      << mesh.nFaces() << " triangles, mean/gaussian curvature per vertex)\n"
      << "             " << summaryPath << " (the 'carpus inspect' report)\n";
  std::cout << out.str() << std::flush;
  return 0;
}

CommandRunner setupDemo(CLI::App& app) {
  auto a = std::make_shared<DemoArgs>();
  app.add_option("-o,--output", a->output, "Folder for the demo's outputs (created if missing)")
      ->type_name("DIR")
      ->capture_default_str();
  app.add_option("--generator", a->generator,
                 "Bundled generator polyhedron (data/generators/<name>.obj)")
      ->check(CLI::IsMember({"cube", "genus1", "genus2", "tube", "octahedron"}))
      ->type_name("NAME")
      ->capture_default_str();
  app.add_option("-r,--resolution", a->resolution, "Tessellation grid cells per quad side")
      ->check(CLI::Range(1, 64))
      ->type_name("N")
      ->capture_default_str();
  app.footer("Writes DIR/surface.surface, DIR/tessellation.ply, DIR/tessellation.vtk and DIR/summary.json; "
             "prints a short summary.");
  return [a] { return runDemo(*a); };
}

}  // namespace

CARPUS_REGISTER_COMMAND("demo", "Run the demo on bundled data and write its outputs to a folder", 1,
                        setupDemo);

}  // namespace carpus::cli
