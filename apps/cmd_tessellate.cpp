// carpus tessellate SURFACE -o MESH: a triangle mesh of the smooth surface.
#include <memory>

#include "carpus/surface/mesh_io.h"
#include "carpus/surface/surface_io.h"
#include "commands.h"
#include "surface_report.h"

namespace carpus::cli {
namespace {

struct TessellateArgs {
  std::string surface;
  std::string output;
  int resolution = 8;
  bool ascii = false;
};

int runTessellate(const TessellateArgs& a) {
  checkMeshOutputFormat(a.output);
  checkOutputPath(a.output);
  const ManifoldSurface S = readSurface(a.surface);
  const bool scalars = formatHasScalars(a.output);
  const PolygonMesh mesh = tessellationMesh(S, a.resolution, scalars);
  MeshWriteOptions writeOptions;
  writeOptions.ply = a.ascii ? PlyEncoding::Ascii : PlyEncoding::Binary;
  writeMesh(a.output, mesh, writeOptions);

  nlohmann::json j;
  j["output"] = a.output;
  j["resolution"] = a.resolution;
  j["quads"] = S.nQuads();
  j["vertices"] = mesh.nVertices();
  j["faces"] = mesh.nFaces();
  nlohmann::json names = nlohmann::json::array();
  for (const VertexScalar& s : mesh.scalars) names.push_back(s.name);
  j["scalars"] = names;
  printJson(j);
  return 0;
}

CommandRunner setupTessellate(CLI::App& app) {
  auto a = std::make_shared<TessellateArgs>();
  app.add_option("surface", a->surface, "Surface file (.surface)")->required()->type_name("SURFACE");
  app.add_option("-o,--output", a->output,
                 "Mesh to write; format from the extension: .ply .obj .stl .vtk (PLY and VTK also get "
                 "per-vertex mean_curvature and gaussian_curvature)")
      ->required()
      ->type_name("MESH");
  app.add_option("-r,--resolution", a->resolution, "Grid cells per quad side (2 N^2 triangles per quad)")
      ->check(CLI::Range(1, 256))
      ->type_name("N")
      ->capture_default_str();
  app.add_flag("--ascii", a->ascii, "Write PLY as ASCII instead of binary little-endian");
  app.footer("Prints one line of JSON: output, resolution, quads, vertices, faces, scalars.");
  return [a] { return runTessellate(*a); };
}

}  // namespace

CARPUS_REGISTER_COMMAND("tessellate", "Tessellate a surface into a triangle mesh (PLY, OBJ, STL, VTK)", 20,
                        setupTessellate);

}  // namespace carpus::cli
