// Python bindings of the surface layer: meshes and point clouds (files), generator polyhedra,
// manifold surfaces (build, evaluate, tessellate, save/load, smoothness measures) and SurfaceQuery
// (closest points, ray casts).
#include <algorithm>
#include <cctype>
#include <climits>
#include <cmath>
#include <limits>
#include <sstream>

#include "bindings.h"
#include "carpus/surface/closest_point.h"
#include "carpus/surface/continuity.h"
#include "carpus/surface/manifold_surface.h"
#include "carpus/surface/mesh_io.h"
#include "carpus/surface/point_cloud_io.h"
#include "carpus/surface/polyhedron.h"
#include "carpus/surface/surface_io.h"
#include "carpus/surface/tessellation.h"

namespace carpus::python {

/// The Python face of a batch's seed models (carpus.FootModels): opaque, passed back to closest_points.
struct FootModels {
  std::vector<FootModel> models;
};

namespace {

using namespace pybind11::literals;

// ---- options ------------------------------------------------------------------------------------

int continuityArg(const py::handle& k) {
  if (py::isinstance<py::str>(k)) {
    std::string s = k.cast<std::string>();
    std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    if (s == "inf" || s == "infinity") return kSmoothInfinity;
    CARPUS_THROW_INPUT("surface continuity k must be an integer >= 1 or 'inf', got '", s, "'");
  }
  if (PyFloat_Check(k.ptr())) {
    const double v = k.cast<double>();
    if (std::isinf(v) && v > 0) return kSmoothInfinity;
    if (std::isfinite(v) && v == std::floor(v) && std::abs(v) < 1e9) return static_cast<int>(v);
    CARPUS_THROW_INPUT("surface continuity k must be an integer >= 1 or math.inf, got ", v);
  }
  if (!PyBool_Check(k.ptr()) && PyIndex_Check(k.ptr())) {
    const long long v = k.cast<long long>();
    if (v > INT_MAX / 2 || v < INT_MIN / 2) CARPUS_THROW_INPUT("surface continuity k out of range: ", v);
    return static_cast<int>(v);
  }
  CARPUS_THROW_INPUT("surface continuity k must be an integer >= 1 or math.inf");
}

py::object continuityToPython(int k) {
  if (k == kSmoothInfinity) return py::float_(std::numeric_limits<double>::infinity());
  return py::int_(k);
}

py::dict optionsDict(const SurfaceOptions& o) {
  return py::dict("levels"_a = o.levels, "k"_a = continuityToPython(o.k), "degree"_a = o.degree, "grid"_a = o.grid,
                  "blend_inner"_a = o.blendInner, "blend_outer"_a = o.blendOuter, "limit_depth"_a = o.limitDepth,
                  "smoothing"_a = o.smoothing);
}

// ---- surface points -------------------------------------------------------------------------------

SurfacePoint surfacePoint(const ManifoldSurface& S, long long quad, double s, double t, const char* what,
                          long long index = -1) {
  const std::string at = index < 0 ? std::string(what) : detail::concat(what, " ", index);
  if (quad < 0 || quad >= S.nQuads())
    CARPUS_THROW_INPUT(at, ": quad ", quad, " out of range [0, ", S.nQuads(), ")");
  if (!(s >= 0 && s <= 1)) CARPUS_THROW_INPUT(at, ": s = ", s, " outside [0, 1]");
  if (!(t >= 0 && t <= 1)) CARPUS_THROW_INPUT(at, ": t = ", t, " outside [0, 1]");
  return SurfacePoint{static_cast<int>(quad), s, t};
}

// Surface points from arrays quads, s, t of equal length (an argument of length 1 is broadcast).
std::vector<SurfacePoint> surfacePoints(const ManifoldSurface& S, const py::handle& quads, const py::handle& s,
                                        const py::handle& t) {
  const std::vector<long long> q = intsArg(quads, "quads");
  const std::vector<double> u = realsArg(s, "s"), v = realsArg(t, "t");
  const std::size_t n = std::max({q.size(), u.size(), v.size()});
  auto check = [n](std::size_t size, const char* name) {
    if (size != n && size != 1)
      CARPUS_THROW_INPUT("surface points: ", name, " has ", size, " entries, expected ", n, " (or 1)");
  };
  check(q.size(), "quads");
  check(u.size(), "s");
  check(v.size(), "t");
  std::vector<SurfacePoint> out(n);
  for (std::size_t i = 0; i < n; ++i)
    out[i] = surfacePoint(S, q[q.size() == 1 ? 0 : i], u[u.size() == 1 ? 0 : i], v[v.size() == 1 ? 0 : i],
                          "surface point", static_cast<long long>(i));
  return out;
}

py::array_t<double> vec(const Eigen::Vector3d& x) {
  py::array_t<double> a(3);
  auto r = a.mutable_unchecked<1>();
  for (int i = 0; i < 3; ++i) r(i) = x[i];
  return a;
}

int checkedOrder(int order) {
  if (order < 0 || order > 2) CARPUS_THROW_INPUT("evaluation order must be 0, 1 or 2, got ", order);
  return order;
}

// ---- meshes -------------------------------------------------------------------------------------------

void setScalars(PolygonMesh& mesh, const py::dict& scalars) {
  mesh.scalars.clear();
  for (const auto& item : scalars) {
    VertexScalar v;
    v.name = py::str(item.first).cast<std::string>();
    const std::vector<double> values = realsArg(item.second, "scalars");
    v.values = Eigen::Map<const Eigen::VectorXd>(values.data(), static_cast<Eigen::Index>(values.size()));
    mesh.scalars.push_back(std::move(v));
  }
}

py::dict scalarsDict(const PolygonMesh& mesh) {
  py::dict d;
  for (const VertexScalar& s : mesh.scalars) {
    py::array_t<double> a(static_cast<py::ssize_t>(s.values.size()));
    std::copy(s.values.data(), s.values.data() + s.values.size(), a.mutable_data());
    d[py::str(s.name)] = a;
  }
  return d;
}

py::array_t<int> faceArray(const std::vector<std::vector<int>>& faces, const char* what) {
  const std::size_t k = faces.empty() ? 3 : faces.front().size();
  for (std::size_t f = 0; f < faces.size(); ++f)
    if (faces[f].size() != k)
      CARPUS_THROW_INPUT(what, ": face ", f, " has ", faces[f].size(), " vertices, face 0 has ", k,
                         "; use the list `faces` for mixed polygons");
  py::array_t<int> a({static_cast<py::ssize_t>(faces.size()), static_cast<py::ssize_t>(k)});
  auto r = a.mutable_unchecked<2>();
  for (std::size_t f = 0; f < faces.size(); ++f)
    for (std::size_t j = 0; j < k; ++j) r(static_cast<py::ssize_t>(f), static_cast<py::ssize_t>(j)) = faces[f][j];
  return a;
}

PolygonMesh makeMesh(const py::object& vertices, const py::object& faces, const py::object& normals,
                     const py::object& scalars) {
  PolygonMesh mesh;
  mesh.vertices = vertices.is_none() ? Eigen::MatrixX3d(0, 3) : pointsArg(vertices, "vertices");
  if (!faces.is_none()) mesh.faces = facesArg(faces, "faces");
  mesh.normals = normals.is_none() ? Eigen::MatrixX3d(0, 3) : pointsArg(normals, "normals");
  if (!scalars.is_none()) setScalars(mesh, scalars.cast<py::dict>());
  return mesh;
}

// ---- tessellation -------------------------------------------------------------------------------------

py::tuple tessellationTuple(const Tessellation& T) {
  const PolygonMesh& M = T.mesh;
  py::array_t<int> tri = faceArray(M.faces, "tessellation");
  const std::size_t n = T.sites.size();
  py::array_t<int> quad(static_cast<py::ssize_t>(n));
  py::array_t<double> s(static_cast<py::ssize_t>(n)), t(static_cast<py::ssize_t>(n));
  for (std::size_t i = 0; i < n; ++i) {
    quad.mutable_data()[i] = T.sites[i].quad;
    s.mutable_data()[i] = T.sites[i].s;
    t.mutable_data()[i] = T.sites[i].t;
  }
  return py::make_tuple(toArray(M.vertices), tri, toArray(M.normals), py::make_tuple(quad, s, t));
}

// ---- closest points -------------------------------------------------------------------------------------

py::dict closestDict(const ClosestPoint& c) {
  return py::dict("distance"_a = c.distance, "signed_distance"_a = c.signedDistance, "quad"_a = c.foot.quad,
                  "s"_a = c.foot.s, "t"_a = c.foot.t, "position"_a = vec(c.position), "normal"_a = vec(c.normal),
                  "status"_a = c.status, "iterations"_a = c.iterations, "candidates"_a = c.candidates,
                  "on_boundary"_a = c.onBoundary);
}

py::dict closestArrays(const std::vector<ClosestPoint>& r) {
  const auto n = static_cast<py::ssize_t>(r.size());
  py::array_t<double> distance(n), signedDistance(n), s(n), t(n);
  py::array_t<int> quad(n), iterations(n), candidates(n);
  py::array_t<std::int8_t> status(n);
  py::array_t<bool> onBoundary(n);
  RowMatrixX3d position(n, 3), normal(n, 3);
  for (py::ssize_t i = 0; i < n; ++i) {
    const ClosestPoint& c = r[static_cast<std::size_t>(i)];
    distance.mutable_data()[i] = c.distance;
    signedDistance.mutable_data()[i] = c.signedDistance;
    quad.mutable_data()[i] = c.foot.quad;
    s.mutable_data()[i] = c.foot.s;
    t.mutable_data()[i] = c.foot.t;
    iterations.mutable_data()[i] = c.iterations;
    candidates.mutable_data()[i] = c.candidates;
    status.mutable_data()[i] = static_cast<std::int8_t>(c.status);
    onBoundary.mutable_data()[i] = c.onBoundary;
    position.row(i) = c.position.transpose();
    normal.row(i) = c.normal.transpose();
  }
  return py::dict("distance"_a = distance, "signed_distance"_a = signedDistance, "quad"_a = quad, "s"_a = s,
                  "t"_a = t, "position"_a = toArray(position), "normal"_a = toArray(normal), "status"_a = status,
                  "iterations"_a = iterations, "candidates"_a = candidates, "on_boundary"_a = onBoundary);
}

ManifoldSurface buildSurface(const py::object& generator, const py::object& faces, const SurfaceOptions& o) {
  if (py::isinstance<Polyhedron>(generator)) {
    if (!faces.is_none()) CARPUS_THROW_INPUT("from_generator: faces given together with a Polyhedron");
    const Polyhedron& P = generator.cast<const Polyhedron&>();
    py::gil_scoped_release release;
    return ManifoldSurface::fromGenerator(P, o);
  }
  if (py::isinstance<py::str>(generator) || py::hasattr(generator, "__fspath__")) {
    if (!faces.is_none()) CARPUS_THROW_INPUT("from_generator: faces given together with a file name");
    const std::string path = pathString(generator.cast<std::filesystem::path>());
    py::gil_scoped_release release;
    return ManifoldSurface::fromGenerator(readPolyhedron(path), o);
  }
  if (py::isinstance<PolygonMesh>(generator)) {
    if (!faces.is_none()) CARPUS_THROW_INPUT("from_generator: faces given together with a Mesh");
    const PolygonMesh mesh = generator.cast<PolygonMesh>();
    py::gil_scoped_release release;
    return ManifoldSurface::fromGenerator(Polyhedron::fromMesh(mesh, "generator"), o);
  }
  if (faces.is_none())
    CARPUS_THROW_INPUT("from_generator: expected a Polyhedron, a Mesh, a file name, or vertices and faces");
  PolygonMesh mesh;
  mesh.vertices = pointsArg(generator, "vertices");
  mesh.faces = facesArg(faces, "faces");
  py::gil_scoped_release release;
  return ManifoldSurface::fromGenerator(Polyhedron::fromMesh(mesh, "generator"), o);
}

Polyhedron polyhedronCopy(const PolyhedronTopology& T, const Eigen::MatrixX3d& V) { return Polyhedron{T, V}; }

py::dict continuityDict(const ManifoldSurface& S, const py::object& maxOrder, int samplesPerEdge) {
  const int k = S.options().k;
  const int order = maxOrder.is_none() ? (k == kSmoothInfinity ? 4 : k) : maxOrder.cast<int>();
  ContinuityReport report;
  {
    py::gil_scoped_release release;
    report = measureContinuity(S, order, samplesPerEdge);
  }
  py::array_t<double> jumps(static_cast<py::ssize_t>(report.jumps.size()));
  std::copy(report.jumps.begin(), report.jumps.end(), jumps.mutable_data());
  return py::dict("jumps"_a = jumps, "edge_points"_a = report.edgePoints, "max_order"_a = order);
}

double pouError(const ManifoldSurface& S, int samples, unsigned seed) {
  if (samples < 1) CARPUS_THROW_INPUT("partition of unity: samples must be >= 1, got ", samples);
  py::gil_scoped_release release;
  return partitionOfUnityError(S, samples, seed);
}

Tessellation tessellateReleased(const ManifoldSurface& S, int resolution) {
  py::gil_scoped_release release;
  return tessellate(S, resolution);
}

}  // namespace

int continuityArgument(const py::handle& k) { return continuityArg(k); }

void bindSurface(py::module_& m) {
  py::enum_<Status>(m, "Status", py::arithmetic(),
                    "Outcome of an iterative numerical routine. Batch results store it as int8 codes: "
                    "Success = 0, NoConvergence = 1, NumericalIssue = 2, InvalidInput = 3.")
      .value("Success", Status::Success)
      .value("NoConvergence", Status::NoConvergence)
      .value("NumericalIssue", Status::NumericalIssue)
      .value("InvalidInput", Status::InvalidInput);

  // ---- Mesh ------------------------------------------------------------------------------------------
  py::class_<PolygonMesh>(m, "Mesh",
                          "Polygon mesh as exchanged with files: vertices (n, 3) float64 in mm, faces (lists of "
                          "0-based vertex indices, counter-clockwise seen from outside), optional per-vertex "
                          "normals (n, 3) and named per-vertex scalars (dict name -> (n,) float64). No topology "
                          "checks (Polyhedron validates).")
      .def(py::init(&makeMesh), py::arg("vertices") = py::none(), py::arg("faces") = py::none(),
           py::arg("normals") = py::none(), py::arg("scalars") = py::none(),
           "Mesh(vertices=None, faces=None, normals=None, scalars=None)\n\n"
           "vertices: (n, 3) array, mm. faces: (m, k) integer array or a list of index lists (mixed polygons).\n"
           "normals: (n, 3) unit vectors or None. scalars: dict name -> (n,) array or None.")
      .def_property(
          "vertices", [](const PolygonMesh& M) { return toArray(M.vertices); },
          [](PolygonMesh& M, const py::object& v) { M.vertices = pointsArg(v, "vertices"); },
          "(n, 3) float64 vertex positions, mm (a copy; assign a new array to change them).")
      .def_property(
          "faces", [](const PolygonMesh& M) { return facesToList(M.faces); },
          [](PolygonMesh& M, const py::object& f) { M.faces = facesArg(f, "faces"); },
          "Faces as a list of lists of 0-based vertex indices (a copy). Assign an (m, k) array or a list.")
      .def_property(
          "normals", [](const PolygonMesh& M) { return toArray(M.normals); },
          [](PolygonMesh& M, const py::object& n) {
            M.normals = n.is_none() ? Eigen::MatrixX3d(0, 3) : pointsArg(n, "normals");
          },
          "(n, 3) per-vertex unit normals, or a (0, 3) array when the mesh has none. Assign None to drop.")
      .def_property(
          "scalars", [](const PolygonMesh& M) { return scalarsDict(M); },
          [](PolygonMesh& M, const py::object& d) {
            if (d.is_none()) M.scalars.clear(); else setScalars(M, d.cast<py::dict>());
          },
          "Named per-vertex scalars: dict name -> (n,) float64 (a copy; assign a dict to replace).")
      .def_property_readonly("n_vertices", &PolygonMesh::nVertices, "Number of vertices.")
      .def_property_readonly("n_faces", &PolygonMesh::nFaces, "Number of faces.")
      .def("face_array", [](const PolygonMesh& M) { return faceArray(M.faces, "face_array"); },
           "Faces as an (m, k) int32 array; raises InvalidInput when the faces have different degrees.")
      .def("boundary_vertices", &boundaryVertexIndices,
           "boundary_vertices() -> list of int: indices (ascending) of the vertices on an edge of exactly one "
           "face (e.g. a bone cut at the scan's field of view); empty for a closed mesh.")
      .def("__repr__", [](const PolygonMesh& M) {
        return detail::concat("carpus.Mesh(", M.nVertices(), " vertices, ", M.nFaces(), " faces",
                              M.normals.rows() ? ", normals" : "", M.scalars.empty() ? "" : ", scalars", ")");
      });

  m.def(
      "read_mesh",
      [](const std::filesystem::path& path, double unitScale, bool readVertexData) {
        MeshReadOptions o;
        o.unitScale = unitScale;
        o.readVertexData = readVertexData;
        const std::string p = pathString(path);
        py::gil_scoped_release release;
        return readMesh(p, o);
      },
      py::arg("path"), py::arg("unit_scale") = 1.0, py::arg("read_vertex_data") = true,
      "read_mesh(path, unit_scale=1.0, read_vertex_data=True) -> Mesh\n\n"
      "Reads .obj .off .ply .stl .vtk .iv .wrl (format from the extension, case-insensitive). unit_scale "
      "multiplies the coordinates (e.g. 1000 for a file in metres -> mm). read_vertex_data also reads "
      "normals and per-vertex scalars when the format has them. Faces keep the file's vertex order. "
      "Raises InvalidInput '<path>: line N: ...' for any problem. `path` is a str or os.PathLike.");
  m.def(
      "parse_mesh",
      [](const py::bytes& data, const std::string& name, double unitScale, bool readVertexData) {
        MeshReadOptions o;
        o.unitScale = unitScale;
        o.readVertexData = readVertexData;
        const std::string content = data;
        py::gil_scoped_release release;
        return parseMesh(content, name, o);
      },
      py::arg("data"), py::arg("name"), py::arg("unit_scale") = 1.0, py::arg("read_vertex_data") = true,
      "parse_mesh(data: bytes, name, unit_scale=1.0, read_vertex_data=True) -> Mesh\n\n"
      "Parses mesh file content held in memory; the extension of `name` picks the format and `name` "
      "starts every error message.");
  m.def(
      "write_mesh",
      [](const std::filesystem::path& path, const py::object& mesh, const py::object& faces, const py::object& normals,
         const py::object& scalars, bool plyAscii, bool vtkBinary) {
        PolygonMesh M = meshArg(mesh, faces, "write_mesh");
        if (!normals.is_none()) M.normals = pointsArg(normals, "normals");
        if (!scalars.is_none()) setScalars(M, scalars.cast<py::dict>());
        MeshWriteOptions o;
        o.ply = plyAscii ? PlyEncoding::Ascii : PlyEncoding::Binary;
        o.vtkBinary = vtkBinary;
        const std::string p = pathString(path);
        py::gil_scoped_release release;
        writeMesh(p, M, o);
      },
      py::arg("path"), py::arg("mesh"), py::arg("faces") = py::none(), py::kw_only(), py::arg("normals") = py::none(),
      py::arg("scalars") = py::none(), py::arg("ply_ascii") = false, py::arg("vtk_binary") = false,
      "write_mesh(path, mesh, faces=None, *, normals=None, scalars=None, ply_ascii=False, vtk_binary=False)\n\n"
      "Writes a Mesh, or vertices (n, 3) mm with faces ((m, k) array or list of index lists); normals "
      "(n, 3) and scalars (dict name -> (n,)) are added when given. Format from the extension: .ply "
      "(binary little-endian, or ASCII with ply_ascii), .obj, .stl (binary float32), .vtk (legacy 4.2 ASCII, "
      "or BINARY with vtk_binary). The mesh is validated first and the file written atomically (no partial "
      "file on error). Raises InvalidInput naming the path.");
  m.def("is_mesh_file_extension", [](const std::string& path) { return isMeshFileExtension(path); }, py::arg("path"),
        "True when read_mesh() understands the extension of `path`.");

  m.def(
      "read_point_cloud",
      [](const std::filesystem::path& path, double unitScale) {
        MeshReadOptions o;
        o.unitScale = unitScale;
        const std::string p = pathString(path);
        Eigen::MatrixX3d P;
        {
          py::gil_scoped_release release;
          P = readPointCloud(p, o);
        }
        return toArray(P);
      },
      py::arg("path"), py::arg("unit_scale") = 1.0,
      "read_point_cloud(path, unit_scale=1.0) -> (n, 3) float64 array, mm\n\n"
      "Text clouds (.xyz .csv .pts .txt: 3 or 6 columns separated by spaces/tabs/commas, '#' comments, an "
      "optional header line) or the vertices of a mesh file. unit_scale multiplies the points.");
  m.def(
      "read_point_cloud_with_normals",
      [](const std::filesystem::path& path, double unitScale) {
        MeshReadOptions o;
        o.unitScale = unitScale;
        const std::string p = pathString(path);
        PointCloud c;
        {
          py::gil_scoped_release release;
          c = readPointCloudWithNormals(p, o);
        }
        return py::make_tuple(toArray(c.points), c.normals.rows() ? py::object(toArray(c.normals)) : py::none());
      },
      py::arg("path"), py::arg("unit_scale") = 1.0,
      "read_point_cloud_with_normals(path, unit_scale=1.0) -> (points (n, 3), normals (n, 3) or None)\n\n"
      "As read_point_cloud; normals from 6-column text files or mesh files that have them.");
  m.def(
      "write_point_cloud",
      [](const std::filesystem::path& path, const py::object& points, const py::object& normals) {
        PointCloud c;
        c.points = pointsArg(points, "points");
        c.normals = normals.is_none() ? Eigen::MatrixX3d(0, 3) : pointsArg(normals, "normals");
        const std::string p = pathString(path);
        py::gil_scoped_release release;
        writePointCloud(p, c);
      },
      py::arg("path"), py::arg("points"), py::arg("normals") = py::none(),
      "write_point_cloud(path, points, normals=None)\n\n"
      "Writes points (n, 3) mm (and normals (n, 3)) as text with round-trip precision: .xyz/.txt space-"
      "separated, .csv with an x,y,z header. Atomic; non-finite values raise InvalidInput.");

  // ---- Polyhedron ------------------------------------------------------------------------------------
  py::class_<Polyhedron>(m, "Polyhedron",
                         "A validated oriented 2-manifold polygon mesh (any genus, closed or with boundary): the "
                         "generator polyhedron of a surface. Topology is checked when built (repeated vertex "
                         "in a face, non-manifold edge/vertex, inconsistent orientation, isolated vertex, "
                         "degenerate face, non-finite coordinate -> InvalidInput).")
      .def(py::init([](const py::object& vertices, const py::object& faces, const std::string& context) {
             PolygonMesh mesh;
             mesh.vertices = pointsArg(vertices, "vertices");
             mesh.faces = facesArg(faces, "faces");
             return Polyhedron::fromMesh(mesh, context);
           }),
           py::arg("vertices"), py::arg("faces"), py::arg("context") = "polyhedron",
           "Polyhedron(vertices, faces, context='polyhedron')\n\n"
           "vertices: (n, 3) array, mm; faces: (m, k) integer array or list of index lists, counter-clockwise "
           "seen from outside. `context` starts the error messages.")
      .def_static(
          "read",
          [](const std::filesystem::path& path) {
            const std::string p = pathString(path);
            py::gil_scoped_release release;
            return readPolyhedron(p);
          },
          py::arg("path"),
          "Polyhedron.read(path) -> Polyhedron: reads OBJ/OFF/PLY/STL/VTK and validates it (errors name the "
          "file).")
      .def_static(
          "from_mesh", [](const PolygonMesh& mesh, const std::string& context) { return Polyhedron::fromMesh(mesh, context); },
          py::arg("mesh"), py::arg("context") = "polyhedron", "Polyhedron.from_mesh(mesh, context='polyhedron')")
      .def_property_readonly("vertices", [](const Polyhedron& P) { return toArray(P.positions); },
                             "(n, 3) float64 vertex positions, mm (a copy).")
      .def_property_readonly("faces", [](const Polyhedron& P) { return facesToList(P.topology.faces()); },
                             "Faces as a list of lists of vertex indices.")
      .def_property_readonly("n_vertices", [](const Polyhedron& P) { return P.topology.nVertices(); }, "Vertex count.")
      .def_property_readonly("n_faces", [](const Polyhedron& P) { return P.topology.nFaces(); }, "Face count.")
      .def_property_readonly("n_edges", [](const Polyhedron& P) { return P.topology.nEdges(); }, "Edge count.")
      .def_property_readonly("n_boundary_loops", [](const Polyhedron& P) { return P.topology.nBoundaryLoops(); },
                             "Number of boundary loops (0 for a closed surface).")
      .def_property_readonly("n_components", [](const Polyhedron& P) { return P.topology.nComponents(); },
                             "Number of connected components.")
      .def_property_readonly("genus", [](const Polyhedron& P) { return P.topology.genus(); },
                             "Genus: sum over components of (2 - chi - b) / 2.")
      .def_property_readonly("euler_characteristic", [](const Polyhedron& P) { return P.topology.eulerCharacteristic(); },
                             "V - E + F.")
      .def_property_readonly("is_closed", [](const Polyhedron& P) { return P.topology.isClosed(); }, "No boundary.")
      .def_property_readonly("is_all_quads", [](const Polyhedron& P) { return P.topology.isAllQuads(); },
                             "Every face is a quad.")
      .def_property_readonly(
          "valences",
          [](const Polyhedron& P) {
            std::vector<int> v(static_cast<std::size_t>(P.topology.nVertices()));
            for (int i = 0; i < P.topology.nVertices(); ++i) v[static_cast<std::size_t>(i)] = P.topology.valence(i);
            return toArray(v);
          },
          "(n,) int32: number of faces around each vertex.")
      .def("to_mesh", &Polyhedron::toMesh, "The polyhedron as a Mesh.")
      .def("__repr__", [](const Polyhedron& P) {
        return detail::concat("carpus.Polyhedron(", P.topology.nVertices(), " vertices, ", P.topology.nFaces(),
                              " faces, genus ", P.topology.genus(), P.topology.isClosed() ? "" : ", open", ")");
      });
  m.def(
      "read_polyhedron",
      [](const std::filesystem::path& path) {
        const std::string p = pathString(path);
        py::gil_scoped_release release;
        return readPolyhedron(p);
      },
      py::arg("path"), "read_polyhedron(path) -> Polyhedron (same as Polyhedron.read).");

  // ---- ManifoldSurface -------------------------------------------------------------------------------
  py::class_<ManifoldSurface>(
      m, "ManifoldSurface",
      "The smooth C^k manifold surface of a generator polyhedron. A surface point is (quad, s, t): a quad of "
      "the manifold polyhedron (0 <= quad < n_quads) and (s, t) in [0, 1]^2; corner k of the quad is at "
      "(0,0), (1,0), (1,1), (0,1). Positions in mm, curvatures in 1/mm. Build with from_generator or load.")
      .def_static(
          "from_generator",
          [](const py::object& generator, const py::object& faces, int levels, const py::object& k, int degree,
             int grid, double blendInner, double blendOuter, int limitDepth, double smoothing) {
            SurfaceOptions o;
            o.levels = levels;
            o.k = continuityArg(k);
            o.degree = degree;
            o.grid = grid;
            o.blendInner = blendInner;
            o.blendOuter = blendOuter;
            o.limitDepth = limitDepth;
            o.smoothing = smoothing;
            return buildSurface(generator, faces, o);
          },
          py::arg("generator"), py::arg("faces") = py::none(), py::kw_only(), py::arg("levels") = 1,
          py::arg("k") = 2, py::arg("degree") = 0, py::arg("grid") = 0, py::arg("blend_inner") = 0.4,
          py::arg("blend_outer") = 0.95, py::arg("limit_depth") = 3, py::arg("smoothing") = 1e-6,
          "ManifoldSurface.from_generator(generator, faces=None, *, levels=1, k=2, degree=0, grid=0,\n"
          "                               blend_inner=0.4, blend_outer=0.95, limit_depth=3, smoothing=1e-6)\n\n"
          "The default surface of a generator: a Polyhedron, a Mesh, a mesh file path, or vertices (n, 3) mm "
          "with faces. levels: Catmull-Clark steps (1..6); k: continuity C^k (int >= 1, or math.inf / 'inf'); "
          "degree: patch degree >= k+1 (0 = k+1, 5 for C^inf); grid: control points per patch side > degree "
          "(0 = degree+2, degree+1 for C^inf); blend_inner/blend_outer: blend radii r0 < r1 < 1; limit_depth: "
          "limit samples on a 2^-depth grid; smoothing: thin-plate weight of the patch fits. Raises "
          "InvalidInput for bad options or a bad generator. Releases the GIL while building.")
      .def_static(
          "load",
          [](const std::filesystem::path& path) {
            const std::string p = pathString(path);
            py::gil_scoped_release release;
            return readSurface(p);
          },
          py::arg("path"),
          "ManifoldSurface.load(path) -> ManifoldSurface: reads a .surface file (bit-exact; errors name the "
          "path and line).")
      .def(
          "save",
          [](const ManifoldSurface& S, const std::filesystem::path& path) {
            const std::string p = pathString(path);
            py::gil_scoped_release release;
            writeSurface(p, S);
          },
          py::arg("path"), "save(path): writes the .surface file atomically (hexadecimal floats, bit-exact).")
      .def("to_text", &formatSurface, "The .surface file content as a str.")
      .def_static("from_text", &parseSurface, py::arg("text"), py::arg("name") = "<string>",
                  "ManifoldSurface.from_text(text, name='<string>'): parses .surface content; `name` starts errors.")
      .def(py::pickle([](const ManifoldSurface& S) { return formatSurface(S); },
                      [](const std::string& text) { return parseSurface(text, "pickle"); }))
      .def_property_readonly("n_quads", &ManifoldSurface::nQuads, "Quads of the manifold polyhedron.")
      .def_property_readonly("n_charts", &ManifoldSurface::nCharts, "Charts (= manifold polyhedron vertices).")
      .def_property_readonly("n_control_points", [](const ManifoldSurface& S) { return S.topology().nControlPoints(); },
                             "Control points: n_charts * grid^2.")
      .def_property_readonly("options", [](const ManifoldSurface& S) { return optionsDict(S.options()); },
                             "Resolved options (dict: levels, k (int or math.inf), degree, grid, blend_inner, "
                             "blend_outer, limit_depth, smoothing).")
      .def_property_readonly("genus", [](const ManifoldSurface& S) { return S.topology().generator.genus(); },
                             "Genus of the generator polyhedron.")
      .def_property_readonly(
          "generator", [](const ManifoldSurface& S) { return polyhedronCopy(S.topology().generator, S.generatorPositions()); },
          "The generator polyhedron (a copy).")
      .def_property_readonly(
          "manifold", [](const ManifoldSurface& S) { return polyhedronCopy(S.topology().manifold, S.manifoldPositions()); },
          "The all-quad manifold polyhedron (a copy); its faces are the surface's quads.")
      .def_property_readonly("generator_positions", [](const ManifoldSurface& S) { return toArray(S.generatorPositions()); },
                             "(n_generator_vertices, 3) mm.")
      .def_property_readonly("manifold_positions", [](const ManifoldSurface& S) { return toArray(S.manifoldPositions()); },
                             "(n_charts, 3) mm.")
      .def_property_readonly(
          "control_points", [](const ManifoldSurface& S) { return toArray(RowMatrixX3d(S.controlPoints())); },
          "(n_control_points, 3) mm; row = chart * grid^2 + i * grid + j.")
      .def(
          "set_generator_positions",
          [](ManifoldSurface& S, const py::object& V) { S.setGeneratorPositions(pointsArg(V, "generator positions")); },
          py::arg("positions"),
          "Sets the generator vertices ((n, 3) mm); manifold vertices and control points go to their defaults.")
      .def(
          "set_manifold_positions",
          [](ManifoldSurface& S, const py::object& V) { S.setManifoldPositions(pointsArg(V, "manifold positions")); },
          py::arg("positions"), "Sets the manifold vertices ((n_charts, 3) mm); control points go to their default.")
      .def(
          "set_control_points",
          [](ManifoldSurface& S, const py::object& G) { S.setControlPoints(ControlPoints(pointsArg(G, "control points"))); },
          py::arg("control_points"), "Sets all control points ((n_control_points, 3) mm).")
      // --- evaluation at one point
      .def(
          "position",
          [](const ManifoldSurface& S, long long quad, double s, double t) {
            return vec(S.position(surfacePoint(S, quad, s, t, "surface point")));
          },
          py::arg("quad"), py::arg("s"), py::arg("t"), "position(quad, s, t) -> (3,) S(quad, s, t), mm.")
      .def(
          "evaluate",
          [](const ManifoldSurface& S, long long quad, double s, double t, int order) {
            const SurfaceJet J = S.evaluate(surfacePoint(S, quad, s, t, "surface point"), checkedOrder(order));
            py::dict d("position"_a = vec(J.position));
            if (order >= 1) {
              d["du"] = vec(J.du);
              d["dv"] = vec(J.dv);
            }
            if (order >= 2) {
              d["duu"] = vec(J.duu);
              d["duv"] = vec(J.duv);
              d["dvv"] = vec(J.dvv);
            }
            return d;
          },
          py::arg("quad"), py::arg("s"), py::arg("t"), py::arg("order") = 2,
          "evaluate(quad, s, t, order=2) -> dict of (3,) arrays: position (mm), and with order >= 1 du, dv "
          "(dS/ds, dS/dt, mm), with order 2 duu, duv, dvv (mm). Derivatives are w.r.t. the quad's (s, t), "
          "singular at an extraordinary corner.")
      .def(
          "normal",
          [](const ManifoldSurface& S, long long quad, double s, double t) {
            return vec(S.normal(surfacePoint(S, quad, s, t, "surface point")));
          },
          py::arg("quad"), py::arg("s"), py::arg("t"), "normal(quad, s, t) -> (3,) unit outward normal.")
      .def(
          "curvature",
          [](const ManifoldSurface& S, long long quad, double s, double t) {
            const SurfaceGeometry g = S.geometry(surfacePoint(S, quad, s, t, "surface point"));
            return py::dict("position"_a = vec(g.position), "normal"_a = vec(g.normal), "k1"_a = g.k1, "k2"_a = g.k2,
                            "d1"_a = vec(g.d1), "d2"_a = vec(g.d2), "mean"_a = g.meanCurvature(),
                            "gaussian"_a = g.gaussianCurvature());
          },
          py::arg("quad"), py::arg("s"), py::arg("t"),
          "curvature(quad, s, t) -> dict: position (3,) mm, normal (3,), principal curvatures k1 >= k2 (1/mm, "
          "positive where the surface bends away from the normal: 1/R on a sphere), principal directions d1, "
          "d2 (3,), mean (1/mm) and gaussian (1/mm^2).")
      .def(
          "partition_of_unity",
          [](const ManifoldSurface& S, long long quad, double s, double t) {
            const SurfacePoint p = surfacePoint(S, quad, s, t, "surface point");
            double w[4];
            S.atlas().partitionOfUnity(p, w);
            py::array_t<double> weights(4);
            py::array_t<int> charts(4);
            for (int c = 0; c < 4; ++c) {
              weights.mutable_data()[c] = w[c];
              charts.mutable_data()[c] = S.atlas().corner(p.quad, c).vertex;
            }
            return py::make_tuple(weights, charts);
          },
          py::arg("quad"), py::arg("s"), py::arg("t"),
          "partition_of_unity(quad, s, t) -> (weights (4,), charts (4,) int32): the normalised blend weights "
          "of the quad's four corner charts at the point (they sum to 1 up to rounding) and the chart indices.")
      // --- vectorised
      .def(
          "positions",
          [](const ManifoldSurface& S, const py::object& quads, const py::object& s, const py::object& t) {
            const std::vector<SurfacePoint> P = surfacePoints(S, quads, s, t);
            RowMatrixX3d X(static_cast<Eigen::Index>(P.size()), 3);
            {
              py::gil_scoped_release release;
              for (std::size_t i = 0; i < P.size(); ++i) X.row(static_cast<Eigen::Index>(i)) = S.position(P[i]).transpose();
            }
            return toArray(X);
          },
          py::arg("quads"), py::arg("s"), py::arg("t"),
          "positions(quads, s, t) -> (n, 3) mm. quads: (n,) integers, s, t: (n,) reals in [0, 1]; an "
          "argument of length 1 (or a scalar) is broadcast.")
      .def(
          "normals",
          [](const ManifoldSurface& S, const py::object& quads, const py::object& s, const py::object& t) {
            const std::vector<SurfacePoint> P = surfacePoints(S, quads, s, t);
            RowMatrixX3d N(static_cast<Eigen::Index>(P.size()), 3);
            {
              py::gil_scoped_release release;
              for (std::size_t i = 0; i < P.size(); ++i) N.row(static_cast<Eigen::Index>(i)) = S.normal(P[i]).transpose();
            }
            return toArray(N);
          },
          py::arg("quads"), py::arg("s"), py::arg("t"), "normals(quads, s, t) -> (n, 3) unit outward normals.")
      .def(
          "evaluate_many",
          [](const ManifoldSurface& S, const py::object& quads, const py::object& s, const py::object& t, int order) {
            checkedOrder(order);
            const std::vector<SurfacePoint> P = surfacePoints(S, quads, s, t);
            const auto n = static_cast<Eigen::Index>(P.size());
            RowMatrixX3d X(n, 3), du(n, 3), dv(n, 3), duu(n, 3), duv(n, 3), dvv(n, 3);
            {
              py::gil_scoped_release release;
              for (Eigen::Index i = 0; i < n; ++i) {
                const SurfaceJet J = S.evaluate(P[static_cast<std::size_t>(i)], order);
                X.row(i) = J.position.transpose();
                du.row(i) = J.du.transpose();
                dv.row(i) = J.dv.transpose();
                duu.row(i) = J.duu.transpose();
                duv.row(i) = J.duv.transpose();
                dvv.row(i) = J.dvv.transpose();
              }
            }
            py::dict d("position"_a = toArray(X));
            if (order >= 1) {
              d["du"] = toArray(du);
              d["dv"] = toArray(dv);
            }
            if (order >= 2) {
              d["duu"] = toArray(duu);
              d["duv"] = toArray(duv);
              d["dvv"] = toArray(dvv);
            }
            return d;
          },
          py::arg("quads"), py::arg("s"), py::arg("t"), py::arg("order") = 2,
          "evaluate_many(quads, s, t, order=2) -> dict of (n, 3) arrays (keys as evaluate).")
      .def(
          "curvatures",
          [](const ManifoldSurface& S, const py::object& quads, const py::object& s, const py::object& t) {
            const std::vector<SurfacePoint> P = surfacePoints(S, quads, s, t);
            const auto n = static_cast<Eigen::Index>(P.size());
            RowMatrixX3d X(n, 3), N(n, 3), d1(n, 3), d2(n, 3);
            std::vector<double> k1(static_cast<std::size_t>(n)), k2(static_cast<std::size_t>(n));
            {
              py::gil_scoped_release release;
              for (Eigen::Index i = 0; i < n; ++i) {
                const SurfaceGeometry g = S.geometry(P[static_cast<std::size_t>(i)]);
                X.row(i) = g.position.transpose();
                N.row(i) = g.normal.transpose();
                d1.row(i) = g.d1.transpose();
                d2.row(i) = g.d2.transpose();
                k1[static_cast<std::size_t>(i)] = g.k1;
                k2[static_cast<std::size_t>(i)] = g.k2;
              }
            }
            std::vector<double> mean(k1.size()), gauss(k1.size());
            for (std::size_t i = 0; i < k1.size(); ++i) {
              mean[i] = 0.5 * (k1[i] + k2[i]);
              gauss[i] = k1[i] * k2[i];
            }
            return py::dict("position"_a = toArray(X), "normal"_a = toArray(N), "k1"_a = toArray(k1),
                            "k2"_a = toArray(k2), "d1"_a = toArray(d1), "d2"_a = toArray(d2), "mean"_a = toArray(mean),
                            "gaussian"_a = toArray(gauss));
          },
          py::arg("quads"), py::arg("s"), py::arg("t"),
          "curvatures(quads, s, t) -> dict: position, normal, d1, d2 (n, 3); k1, k2, mean (n,) 1/mm; "
          "gaussian (n,) 1/mm^2.")
      // --- tessellation and measures
      .def(
          "tessellate", [](const ManifoldSurface& S, int resolution) { return tessellationTuple(tessellateReleased(S, resolution)); },
          py::arg("resolution") = 8,
          "tessellate(resolution=8) -> (vertices (V, 3) mm, triangles (T, 3) int32, normals (V, 3), sites)\n\n"
          "A watertight triangle mesh of the smooth surface on a uniform (s, t) grid with `resolution` (1..256) "
          "cells per quad side (2 N^2 triangles per quad; vertices on shared edges are shared). Triangles are "
          "counter-clockwise (outward). sites = (quad (V,) int32, s (V,), t (V,)) is the surface point of each "
          "vertex, so S.positions(*sites) == vertices.")
      .def(
          "tessellate_mesh",
          [](const ManifoldSurface& S, int resolution, bool curvatureScalars) {
            Tessellation T = tessellateReleased(S, resolution);
            if (curvatureScalars) {
              py::gil_scoped_release release;
              VertexScalar mean{"mean_curvature", Eigen::VectorXd(T.mesh.nVertices())};
              VertexScalar gauss{"gaussian_curvature", Eigen::VectorXd(T.mesh.nVertices())};
              for (int i = 0; i < T.mesh.nVertices(); ++i) {
                const SurfaceGeometry g = S.geometry(T.sites[static_cast<std::size_t>(i)]);
                mean.values[i] = g.meanCurvature();
                gauss.values[i] = g.gaussianCurvature();
              }
              T.mesh.scalars.push_back(std::move(mean));
              T.mesh.scalars.push_back(std::move(gauss));
            }
            return T.mesh;
          },
          py::arg("resolution") = 8, py::arg("curvature_scalars") = false,
          "tessellate_mesh(resolution=8, curvature_scalars=False) -> Mesh: the tessellation as a Mesh with "
          "per-vertex normals (and scalars mean_curvature (1/mm), gaussian_curvature (1/mm^2)), ready for "
          "write_mesh.")
      .def("partition_of_unity_error", &pouError, py::arg("samples") = 1000, py::arg("seed") = 1,
           "partition_of_unity_error(samples=1000, seed=1) -> float: max |sum of normalised blend weights - 1| "
           "over `samples` random surface points (a rounding-level number, ~1e-16).")
      .def("continuity", &continuityDict, py::arg("max_order") = py::none(), py::arg("samples_per_edge") = 7,
           "continuity(max_order=None, samples_per_edge=7) -> dict: jumps ((max_order + 1,) array: jumps[j] = "
           "max relative jump of the j-th derivatives across quad edges, measured in chart coordinates), "
           "edge_points (int), max_order (default k, or 4 for C^inf; at most 10). Releases the GIL.")
      .def("__repr__", [](const ManifoldSurface& S) {
        const SurfaceOptions& o = S.options();
        return detail::concat("carpus.ManifoldSurface(", S.nQuads(), " quads, ", S.nCharts(), " charts, genus ",
                              S.topology().generator.genus(), ", C^", o.k == kSmoothInfinity ? std::string("inf") : std::to_string(o.k),
                              ", degree ", o.degree, ", grid ", o.grid, ")");
      });

  m.def(
      "read_surface",
      [](const std::filesystem::path& path) {
        const std::string p = pathString(path);
        py::gil_scoped_release release;
        return readSurface(p);
      },
      py::arg("path"), "read_surface(path) -> ManifoldSurface (same as ManifoldSurface.load).");
  m.def(
      "write_surface",
      [](const std::filesystem::path& path, const ManifoldSurface& S) {
        const std::string p = pathString(path);
        py::gil_scoped_release release;
        writeSurface(p, S);
      },
      py::arg("path"), py::arg("surface"), "write_surface(path, surface): same as surface.save(path).");
  m.def(
      "tessellate", [](const ManifoldSurface& S, int resolution) { return tessellationTuple(tessellateReleased(S, resolution)); },
      py::arg("surface"), py::arg("resolution") = 8,
      "tessellate(surface, resolution=8) -> (vertices, triangles, normals, sites): see ManifoldSurface.tessellate.");
  m.def("partition_of_unity_error", &pouError, py::arg("surface"), py::arg("samples") = 1000, py::arg("seed") = 1,
        "partition_of_unity_error(surface, samples=1000, seed=1) -> float: max |sum of the normalised blend "
        "weights - 1| over random surface points.");
  m.def("measure_continuity", &continuityDict, py::arg("surface"), py::arg("max_order") = py::none(),
        py::arg("samples_per_edge") = 7,
        "measure_continuity(surface, max_order=None, samples_per_edge=7) -> dict(jumps, edge_points, max_order): "
        "see ManifoldSurface.continuity.");

  // ---- FootModels ---------------------------------------------------------------------------------------
  py::class_<FootModels>(
      m, "FootModels",
      "The smooth surface's second-order model at each foot of a closest_points call (keep_models=True): "
      "passed back as models=... to a later call on the same SurfaceQuery, each warm query takes its first "
      "Newton step from it without evaluating the surface at the seed (docs/closest_point.md, \"Seed "
      "models\"). Opaque; len() is the number of rows.")
      .def("__len__", [](const FootModels& f) { return f.models.size(); })
      .def(
          "feet",
          [](const FootModels& f) {
            std::vector<SurfacePoint> feet(f.models.size());
            for (std::size_t i = 0; i < f.models.size(); ++i) feet[i] = f.models[i].foot;
            return surfacePointsToArrays(feet);
          },
          "feet() -> (quads (n,) int32, s (n,), t (n,)): the foot points the models belong to.")
      .def("__repr__", [](const FootModels& f) {
        std::size_t with = 0;
        for (const FootModel& m : f.models) with += m.hasModel();
        return "<carpus.FootModels: " + std::to_string(f.models.size()) + " feet, " + std::to_string(with) +
               " with a model>";
      });

  // ---- SurfaceQuery ------------------------------------------------------------------------------------
  py::class_<SurfaceQuery>(
      m, "SurfaceQuery",
      "Exact closest points and ray hits on a manifold surface: an Embree BVH of the tessellation culls "
      "candidates (radius padded by the tessellation error), then Newton refines them on the smooth surface "
      "in double. Holds a copy of the surface; thread-safe once built. Distances in mm.")
      .def(py::init([](const ManifoldSurface& S, int resolution, int maxIterations, double tolerance, double errorSafety,
                       bool exact) {
             SurfaceQueryOptions o;
             o.exact = exact;
             o.resolution = resolution;
             o.maxIterations = maxIterations;
             o.tolerance = tolerance;
             o.errorSafety = errorSafety;
             std::unique_ptr<SurfaceQuery> q;
             {
               py::gil_scoped_release release;
               q = std::make_unique<SurfaceQuery>(S, o);
             }
             return q;
           }),
           py::arg("surface"), py::kw_only(), py::arg("resolution") = 4, py::arg("max_iterations") = 40,
           py::arg("tolerance") = 1e-12, py::arg("error_safety") = 1.5, py::arg("exact") = false,
           "SurfaceQuery(surface, *, resolution=4, max_iterations=40, tolerance=1e-12, error_safety=1.5, exact=False)\n\n"
           "resolution: tessellation cells per quad side for the BVH; max_iterations: Newton iterations per "
           "candidate; tolerance: relative step size of convergence; error_safety: factor on the sampled "
           "tessellation error; exact: global queries refine every candidate region that could hold a closer "
           "point (1.5-2.5x slower; the default can return a local minimum up to ~0.01 mm farther where the "
           "distance is nearly flat, e.g. near the focal surface of a concave region). Releases the GIL while "
           "building.")
      .def_property_readonly(
          "surface", [](const SurfaceQuery& Q) { return ManifoldSurface(Q.surface()); }, "The queried surface (a copy).")
      .def_property_readonly("tessellation_error", &SurfaceQuery::tessellationError,
                             "Sampled bound (mm) on the distance between the BVH tessellation and the smooth "
                             "surface, times error_safety.")
      .def("tessellation", [](const SurfaceQuery& Q) { return tessellationTuple(Q.tessellation()); },
           "tessellation() -> (vertices, triangles, normals, sites) of the BVH (see ManifoldSurface.tessellate).")
      .def(
          "closest_point",
          [](const SurfaceQuery& Q, const py::object& x) {
            const Eigen::Vector3d p = vectorArg(x, "point");
            ClosestPoint c;
            {
              py::gil_scoped_release release;
              c = Q.closestPoint(p);
            }
            return closestDict(c);
          },
          py::arg("point"),
          "closest_point(point) -> dict for one (3,) point (mm): distance (mm), signed_distance (mm, negative "
          "on the inner side of the normal), quad, s, t (the foot point), position (3,), normal (3,) unit "
          "outward, status (carpus.Status), iterations, candidates, on_boundary. Raises InvalidInput for a "
          "non-finite point.")
      .def(
          "closest_point_from",
          [](const SurfaceQuery& Q, const py::object& x, long long quad, double s, double t) {
            const Eigen::Vector3d p = vectorArg(x, "point");
            const SurfacePoint seed = surfacePoint(Q.surface(), quad, s, t, "seed");
            ClosestPoint c;
            {
              py::gil_scoped_release release;
              c = Q.closestPointFrom(p, seed);
            }
            return closestDict(c);
          },
          py::arg("point"), py::arg("quad"), py::arg("s"), py::arg("t"),
          "closest_point_from(point, quad, s, t) -> dict (as closest_point): local refinement from the seed "
          "(quad, s, t), no BVH query; the global answer when the seed is near it.")
      .def(
          "closest_points",
          [](const SurfaceQuery& Q, const py::object& points, int threads, const py::object& seeds, bool certified,
             const py::object& models, bool keepModels) {
            const Eigen::MatrixX3d X = pointsArg(points, "points");
            std::vector<SurfacePoint> seedPoints;
            const bool warm = !seeds.is_none();
            const FootModels* seedModels = nullptr;
            if (!models.is_none()) {
              if (warm) CARPUS_THROW_INPUT("closest_points: give seeds or models, not both");
              seedModels = &models.cast<const FootModels&>();
            }
            if (warm) {
              const py::tuple st = seeds.cast<py::tuple>();
              if (st.size() != 3) CARPUS_THROW_INPUT("closest_points: seeds must be a tuple (quads, s, t)");
              seedPoints = surfacePoints(Q.surface(), st[0], st[1], st[2]);
            }
            std::vector<ClosestPoint> r;
            FootModels kept;
            {
              py::gil_scoped_release release;
              std::vector<FootModel>* out = keepModels ? &kept.models : nullptr;
              // Bare seeds that start a chain of models go through the model path as models without one.
              std::vector<FootModel> bare;
              const std::vector<FootModel>* modelSeeds = seedModels ? &seedModels->models : nullptr;
              if (warm && keepModels) {
                bare.resize(seedPoints.size());
                for (std::size_t i = 0; i < seedPoints.size(); ++i) bare[i].foot = seedPoints[i];
                modelSeeds = &bare;
              }
              if (modelSeeds) {
                r = certified ? Q.closestPointsSeeded(X, *modelSeeds, threads, out)
                              : Q.closestPointsFrom(X, *modelSeeds, threads, out);
              } else if (!warm) {
                r = Q.closestPoints(X, threads, out);
              } else if (certified) {
                r = Q.closestPointsSeeded(X, seedPoints, threads);
              } else {
                r = Q.closestPointsFrom(X, seedPoints, threads);
              }
            }
            py::dict d = closestArrays(r);
            if (keepModels) d["models"] = py::cast(std::move(kept));
            return d;
          },
          py::arg("points"), py::kw_only(), py::arg("threads") = 0, py::arg("seeds") = py::none(),
          py::arg("certified") = false, py::arg("models") = py::none(), py::arg("keep_models") = false,
          "closest_points(points, *, threads=0, seeds=None, certified=False, models=None, keep_models=False) -> dict of "
          "numpy arrays for the rows of `points` "
          "((n, 3), mm):\n"
          "  distance (n,) mm, signed_distance (n,) mm, quad (n,) int32, s (n,), t (n,), position (n, 3) mm,\n"
          "  normal (n, 3), status (n,) int8 (carpus.Status codes, 0 = Success), iterations (n,) int32,\n"
          "  candidates (n,) int32, on_boundary (n,) bool.\n"
          "Parallel over `threads` (0 = all cores), identical results for any thread count; the GIL is "
          "released. seeds=(quads, s, t) warm-starts row i from seed i: a local refinement, or with certified=True "
          "the global answer searched from the seed's (the cold query's or closer; without seeds every query "
          "is global). keep_models=True adds 'models', a carpus.FootModels of the answers; models=that object "
          "(from a call on this query) warm-starts row i from model i like seeds (with certified=True too), one "
          "surface evaluation fewer per row. Raises InvalidInput naming the first non-finite row or bad seed.")
      .def(
          "intersect",
          [](const SurfaceQuery& Q, const py::object& origin, const py::object& direction, double tMin, double tMax) {
            const Eigen::Vector3d o = vectorArg(origin, "origin"), d = vectorArg(direction, "direction");
            RayHit h;
            {
              py::gil_scoped_release release;
              h = Q.intersect(o, d, tMin, tMax);
            }
            return py::dict("hit"_a = h.hit, "ray_t"_a = h.t, "quad"_a = h.foot.quad, "s"_a = h.foot.s, "t"_a = h.foot.t,
                            "position"_a = vec(h.position), "normal"_a = vec(h.normal), "status"_a = h.status);
          },
          py::arg("origin"), py::arg("direction"), py::arg("t_min") = 0.0, py::arg("t_max") = 1e30,
          "intersect(origin, direction, t_min=0, t_max=1e30) -> dict: hit (bool), ray_t (mm along the "
          "normalised direction: point = origin + ray_t * direction / |direction|), quad, s, t, position (3,), "
          "normal (3,), status. First hit of the ray with the smooth surface; origin, direction (3,).")
      .def(
          "tessellation_distance",
          [](const SurfaceQuery& Q, const py::object& x) {
            const Eigen::Vector3d p = vectorArg(x, "point");
            if (!p.allFinite()) CARPUS_THROW_INPUT("tessellation_distance: non-finite point");
            int triangle = -1;
            const double d = Q.tessellationDistance(p, &triangle);
            return py::make_tuple(d, triangle);
          },
          py::arg("point"),
          "tessellation_distance(point) -> (distance mm, triangle): raw Embree closest point on the float "
          "tessellation (what a mesh-only tool gives; differs from the smooth distance by up to "
          "tessellation_error).");
}

}  // namespace carpus::python
