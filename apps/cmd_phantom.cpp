// carpus phantom --shape NAME -o DIR: CT-style phantom bone data with known truth.
#include <filesystem>
#include <memory>

#include "carpus/fit/phantom.h"
#include "commands.h"

namespace carpus::cli {
namespace {

struct PhantomArgs {
  std::string shape = "scaphoid", output;
  double slice = 1.0, spacing = 0.1, noise = 0.0, spurious = 0.0;
  unsigned seed = 1;
};

int runPhantom(const PhantomArgs& a) {
  const fit::PhantomShape shape = fit::makeShape(a.shape);
  fit::CtOptions o;
  o.sliceSpacing = a.slice;
  o.contourSpacing = a.spacing;
  o.noiseSigma = a.noise;
  o.seed = a.seed;
  o.spuriousFraction = a.spurious;
  const fit::CtSampling ct = fit::sampleCt(shape, o);
  std::error_code ec;
  std::filesystem::create_directories(a.output, ec);
  if (ec) throw InvalidInput(a.output + ": cannot create the output folder: " + ec.message());
  fit::writePhantom(a.output, shape, ct);
  nlohmann::json j;
  j["shape"] = a.shape;
  j["output"] = a.output;
  j["points"] = ct.points.rows();
  j["slices"] = ct.slicePositions.size();
  j["contours"] = ct.nContours;
  j["noise_floor_mm"] = ct.noiseFloor;
  j["files"] = {"points.xyz", "truth.ply", "generator.obj"};
  printJson(j);
  return 0;
}

CommandRunner setupPhantom(CLI::App& app) {
  auto a = std::make_shared<PhantomArgs>();
  app.add_option("--shape", a->shape, "scaphoid, lunate, capitate, torus or radius")->capture_default_str();
  app.add_option("-o,--output", a->output, "Output folder (created if missing)")->required()->type_name("DIR");
  app.add_option("--slice-mm", a->slice, "Distance between CT slices")->check(CLI::Range(0.05, 20.0))->capture_default_str();
  app.add_option("--spacing-mm", a->spacing, "Point spacing along contours")->check(CLI::Range(0.005, 5.0))->capture_default_str();
  app.add_option("--noise-mm", a->noise, "In-plane Gaussian noise sigma")->check(CLI::Range(0.0, 5.0))->capture_default_str();
  app.add_option("--spurious", a->spurious, "Fraction of spurious points inside the bone")->check(CLI::Range(0.0, 0.5));
  app.add_option("--seed", a->seed, "Random seed")->capture_default_str();
  app.footer("Writes DIR/points.xyz, DIR/truth.ply, DIR/generator.obj (and more, see docs/phantom.md); prints JSON.");
  return [a] { return runPhantom(*a); };
}

}  // namespace

CARPUS_REGISTER_COMMAND("phantom", "Write CT-style phantom bone points, truth mesh and generator", 35, setupPhantom);

}  // namespace carpus::cli
