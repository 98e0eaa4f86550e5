// carpus surface GENERATOR -o SURFACE: the default manifold surface of a generator polyhedron.
#include <memory>

#include "carpus/surface/error.h"
#include "carpus/surface/manifold_surface.h"
#include "carpus/surface/polyhedron.h"
#include "carpus/surface/surface_io.h"
#include "commands.h"
#include "surface_report.h"

namespace carpus::cli {
namespace {

struct SurfaceArgs {
  std::string generator;
  std::string output;
  int levels = 1;
  std::string k = "2";
  int degree = 0;
  int grid = 0;
};

int runSurface(const SurfaceArgs& a) {
  SurfaceOptions options;
  options.levels = a.levels;
  options.k = parseContinuity(a.k);
  options.degree = a.degree;
  options.grid = a.grid;
  // The rules of SurfaceOptions that involve two options (the library checks them all again).
  if (options.k != kSmoothInfinity && options.degree != 0 && options.degree < options.k + 1)
    throw UsageError("--degree " + std::to_string(options.degree) + " is too small for C^" + a.k +
                     ": the patch degree must be >= k + 1 = " + std::to_string(options.k + 1));
  if (options.degree != 0 && options.grid != 0 && options.grid <= options.degree)
    throw UsageError("--grid " + std::to_string(options.grid) + " must be > --degree " +
                     std::to_string(options.degree));
  if (options.k == kSmoothInfinity && options.grid != 0) {
    const int degree = options.degree != 0 ? options.degree : 5;
    if (options.grid != degree + 1)
      throw UsageError("--grid " + std::to_string(options.grid) +
                       ": a C^inf surface has single polynomial patches, so the grid must be degree + 1 = " +
                       std::to_string(degree + 1));
  }
  checkOutputPath(a.output);

  const Polyhedron generator = readPolyhedron(a.generator);
  const ManifoldSurface S = ManifoldSurface::fromGenerator(generator, options);
  writeSurface(a.output, S);

  nlohmann::json j;
  j["output"] = a.output;
  j["generator"] = a.generator;
  j.update(structureSummary(S));
  printJson(j);
  return 0;
}

CommandRunner setupSurface(CLI::App& app) {
  auto a = std::make_shared<SurfaceArgs>();
  app.add_option("generator", a->generator,
                 "Generator polyhedron (.obj .off .ply .stl .vtk .iv .wrl, mm): oriented, manifold, "
                 "closed or with boundary, any genus")
      ->required()
      ->type_name("GENERATOR");
  app.add_option("-o,--output", a->output, "Surface file to write (.surface)")->required()->type_name("SURFACE");
  app.add_option("--levels", a->levels, "Catmull-Clark steps from generator to manifold polyhedron")
      ->check(CLI::Range(1, 6))
      ->type_name("L")
      ->capture_default_str();
  app.add_option("--k", a->k, "Continuity C^k of the surface: an integer >= 1 or 'inf'")
      ->check(continuityValidator())
      ->type_name("K|inf")
      ->capture_default_str();
  app.add_option("--degree", a->degree, "B-spline patch degree p >= k+1 (0 = k+1, 5 for C^inf)")
      ->check(CLI::Range(0, 9))
      ->type_name("P")
      ->capture_default_str();
  app.add_option("--grid", a->grid, "Control points per patch direction m > p (0 = p+2, p+1 for C^inf)")
      ->check(CLI::Range(0, 16))
      ->type_name("M")
      ->capture_default_str();
  app.footer("Prints one line of JSON: output, generator, quads, charts, control_points, generator_vertices, "
             "generator_edges, generator_faces, genus, boundary_loops, components, levels, k, degree, grid.");
  return [a] { return runSurface(*a); };
}

}  // namespace

CARPUS_REGISTER_COMMAND("surface", "Build the manifold surface of a generator polyhedron (.surface file)", 10,
                        setupSurface);

}  // namespace carpus::cli
