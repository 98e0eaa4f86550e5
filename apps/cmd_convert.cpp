// carpus convert IN OUT: any mesh or point-cloud format carpus reads to any it writes.
#include <memory>

#include "carpus/surface/mesh_io.h"
#include "carpus/surface/point_cloud_io.h"
#include "commands.h"

namespace carpus::cli {
namespace {

struct ConvertArgs {
  std::string input, output;
  double scale = 1.0;
  bool ascii = false, vtkBinary = false;
};

std::string lowerExtension(const std::string& path) {
  const auto dot = path.find_last_of('.');
  std::string e = dot == std::string::npos ? "" : path.substr(dot);
  for (char& c : e) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return e;
}

bool isPointCloudText(const std::string& path) {
  const std::string e = lowerExtension(path);
  return e == ".xyz" || e == ".csv" || e == ".pts" || e == ".txt";
}

int runConvert(const ConvertArgs& a) {
  const std::string outExt = lowerExtension(a.output);
  const bool outCloud = isPointCloudText(a.output);
  if (!outCloud && outExt != ".ply" && outExt != ".obj" && outExt != ".stl" && outExt != ".vtk")
    throw UsageError(a.output + ": unsupported output format '" + outExt +
                     "' (writes .ply .obj .stl .vtk meshes and .xyz .csv .txt point clouds)");
  checkOutputPath(a.output);
  MeshReadOptions ro;
  ro.unitScale = a.scale;
  nlohmann::json j;
  j["input"] = a.input;
  j["output"] = a.output;
  if (isPointCloudText(a.input)) {
    const PointCloud cloud = readPointCloudWithNormals(a.input, ro);
    if (!outCloud) {
      if (outExt == ".stl") throw UsageError(a.output + ": a point cloud has no faces to write as STL");
      PolygonMesh m;
      m.vertices = cloud.points;
      if (cloud.normals.rows() == cloud.points.rows()) m.normals = cloud.normals;
      if (outExt != ".ply" && outExt != ".vtk" && outExt != ".obj")
        throw UsageError(a.output + ": cannot write a point cloud as " + outExt);
      MeshWriteOptions wo;
      wo.ply = a.ascii ? PlyEncoding::Ascii : PlyEncoding::Binary;
      wo.vtkBinary = a.vtkBinary;
      writeMesh(a.output, m, wo);
    } else {
      writePointCloud(a.output, cloud);
    }
    j["vertices"] = cloud.points.rows();
    j["faces"] = 0;
  } else {
    const PolygonMesh m = readMesh(a.input, ro);
    if (outCloud) {
      writePointCloud(a.output, m.vertices);
    } else {
      MeshWriteOptions wo;
      wo.ply = a.ascii ? PlyEncoding::Ascii : PlyEncoding::Binary;
      wo.vtkBinary = a.vtkBinary;
      writeMesh(a.output, m, wo);
    }
    j["vertices"] = m.nVertices();
    j["faces"] = outCloud ? 0 : m.nFaces();
    j["input_faces"] = m.nFaces();
  }
  printJson(j);
  return 0;
}

CommandRunner setupConvert(CLI::App& app) {
  auto a = std::make_shared<ConvertArgs>();
  app.add_option("input", a->input, "Mesh (.obj .off .ply .stl .vtk .iv .wrl) or point cloud (.xyz .csv .pts .txt)")
      ->required()
      ->type_name("IN");
  app.add_option("output", a->output, "Output: .ply .obj .stl .vtk mesh, or .xyz .csv .txt points")->required()->type_name("OUT");
  app.add_option("--scale", a->scale, "Multiply coordinates (e.g. 1000 for a file in metres)")->capture_default_str();
  app.add_flag("--ascii", a->ascii, "PLY as ASCII instead of binary little-endian");
  app.add_flag("--vtk-binary", a->vtkBinary, "VTK legacy BINARY (big-endian) instead of ASCII");
  app.footer("Prints one line of JSON: input, output, vertices, faces (written), input_faces.");
  return [a] { return runConvert(*a); };
}

}  // namespace

CARPUS_REGISTER_COMMAND("convert", "Convert meshes and point clouds between formats (format from the extension)", 90,
                        setupConvert);

}  // namespace carpus::cli
