// carpus inspect SURFACE: structure and measured smoothness of a surface file, as JSON.
#include <memory>

#include "carpus/surface/surface_io.h"
#include "commands.h"
#include "surface_report.h"

namespace carpus::cli {
namespace {

struct InspectArgs {
  std::string surface;
  InspectOptions options;
};

int runInspect(const InspectArgs& a) {
  const ManifoldSurface S = readSurface(a.surface);
  nlohmann::json j;
  j["surface"] = a.surface;
  j.update(inspectSurface(S, a.options));
  printJson(j);
  return 0;
}

CommandRunner setupInspect(CLI::App& app) {
  auto a = std::make_shared<InspectArgs>();
  app.add_option("surface", a->surface, "Surface file (.surface)")->required()->type_name("SURFACE");
  app.add_option("--samples", a->options.partitionSamples,
                 "Random surface points for partition_of_unity_max_error")
      ->check(CLI::Range(1, 100000000))
      ->type_name("N")
      ->capture_default_str();
  app.add_option("--edge-samples", a->options.samplesPerEdge,
                 "Points per interior quad edge for continuity_jumps")
      ->check(CLI::Range(1, 1000))
      ->type_name("N")
      ->capture_default_str();
  app.footer("Prints one line of JSON; fields in docs/cli.md (quads, charts, genus, valences, "
             "partition_of_unity_max_error, continuity_jumps, bbox_diagonal_mm, ...).");
  return [a] { return runInspect(*a); };
}

}  // namespace

CARPUS_REGISTER_COMMAND("inspect", "Report structure and measured smoothness of a surface as JSON", 30,
                        setupInspect);

}  // namespace carpus::cli
