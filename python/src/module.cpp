// The carpus Python module: exceptions, argument helpers and the layer bindings (surface.cpp,
// kinematics.cpp, registration.cpp, fit.cpp, analysis.cpp). Built by python/CMakeLists.txt; see docs/python.md.
#include <sstream>

#include "bindings.h"

#ifndef CARPUS_VERSION
#define CARPUS_VERSION "unknown"
#endif

namespace carpus::python {

namespace {

std::string shapeString(const py::array& a) {
  std::ostringstream os;
  os << "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) os << (i ? ", " : "") << a.shape(i);
  if (a.ndim() == 1) os << ",";
  os << ")";
  return os.str();
}

// A float64 C-contiguous copy/view of obj; InvalidInput when numpy cannot make numbers of it.
py::array_t<double, py::array::c_style | py::array::forcecast> realArray(const py::handle& obj, const char* name) {
  if (obj.is_none()) CARPUS_THROW_INPUT(name, ": expected an array of numbers, got None");
  auto a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(obj);
  if (!a) CARPUS_THROW_INPUT(name, ": expected an array of numbers, got ", std::string(py::str(py::type::of(obj).attr("__name__"))));
  return a;
}

}  // namespace

Eigen::MatrixX3d pointsArg(const py::handle& obj, const char* name) {
  const auto a = realArray(obj, name);
  if (a.ndim() == 1 && a.shape(0) == 0) return Eigen::MatrixX3d(0, 3);
  if (a.ndim() != 2 || a.shape(1) != 3)
    CARPUS_THROW_INPUT(name, ": expected an (n, 3) array, got shape ", shapeString(a));
  Eigen::MatrixX3d M(a.shape(0), 3);
  auto r = a.unchecked<2>();
  for (py::ssize_t i = 0; i < r.shape(0); ++i)
    for (int j = 0; j < 3; ++j) M(i, j) = r(i, j);
  return M;
}

Eigen::Vector3d vectorArg(const py::handle& obj, const char* name) {
  const auto a = realArray(obj, name);
  if (a.ndim() != 1 || a.shape(0) != 3) CARPUS_THROW_INPUT(name, ": expected a (3,) vector, got shape ", shapeString(a));
  auto r = a.unchecked<1>();
  return Eigen::Vector3d(r(0), r(1), r(2));
}

namespace {
template <int N>
Eigen::Matrix<double, N, N> squareArg(const py::handle& obj, const char* name) {
  const auto a = realArray(obj, name);
  if (a.ndim() != 2 || a.shape(0) != N || a.shape(1) != N)
    CARPUS_THROW_INPUT(name, ": expected a (", N, ", ", N, ") matrix, got shape ", shapeString(a));
  auto r = a.template unchecked<2>();
  Eigen::Matrix<double, N, N> M;
  for (int i = 0; i < N; ++i)
    for (int j = 0; j < N; ++j) M(i, j) = r(i, j);
  return M;
}
}  // namespace

Eigen::Matrix3d matrix3Arg(const py::handle& obj, const char* name) { return squareArg<3>(obj, name); }
Eigen::Matrix4d matrix4Arg(const py::handle& obj, const char* name) { return squareArg<4>(obj, name); }

std::vector<long long> intsArg(const py::handle& obj, const char* name) {
  if (obj.is_none()) CARPUS_THROW_INPUT(name, ": expected integers, got None");
  py::array a = py::array::ensure(obj);
  if (!a) CARPUS_THROW_INPUT(name, ": expected an array of integers");
  const char kind = a.dtype().kind();
  if (a.size() > 0 && kind != 'i' && kind != 'u')
    CARPUS_THROW_INPUT(name, ": expected integers, got an array of dtype ", std::string(py::str(a.dtype())));
  if (a.ndim() > 1) CARPUS_THROW_INPUT(name, ": expected a 1-D array, got shape ", shapeString(a));
  auto b = py::array_t<long long, py::array::c_style | py::array::forcecast>::ensure(a);
  std::vector<long long> out(static_cast<std::size_t>(b.size()));
  const long long* p = b.data();
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = p[i];
  return out;
}

std::vector<double> realsArg(const py::handle& obj, const char* name) {
  const auto a = realArray(obj, name);
  if (a.ndim() > 1) CARPUS_THROW_INPUT(name, ": expected a 1-D array, got shape ", shapeString(a));
  const double* p = a.data();
  return std::vector<double>(p, p + a.size());
}

std::vector<std::vector<int>> facesArg(const py::handle& obj, const char* name) {
  std::vector<std::vector<int>> faces;
  auto index = [&](const py::handle& h, std::size_t f) {
    if (PyBool_Check(h.ptr()) || !PyIndex_Check(h.ptr()))
      CARPUS_THROW_INPUT(name, ": face ", f, ": vertex indices must be integers, got ",
                         std::string(py::str(py::type::of(h).attr("__name__"))));
    const long long v = h.cast<long long>();
    if (v < -2147483647LL || v > 2147483647LL) CARPUS_THROW_INPUT(name, ": face ", f, ": vertex index ", v, " out of range");
    return static_cast<int>(v);
  };
  if (py::isinstance<py::array>(obj)) {
    py::array a = py::reinterpret_borrow<py::array>(obj);
    const char kind = a.dtype().kind();
    if (a.ndim() != 2 || (a.size() > 0 && kind != 'i' && kind != 'u'))
      CARPUS_THROW_INPUT(name, ": expected an (m, k) integer array or a list of index lists, got shape ",
                         shapeString(a), " dtype ", std::string(py::str(a.dtype())));
    auto b = py::array_t<long long, py::array::c_style | py::array::forcecast>::ensure(a);
    auto r = b.unchecked<2>();
    faces.resize(static_cast<std::size_t>(r.shape(0)));
    for (py::ssize_t i = 0; i < r.shape(0); ++i) {
      for (py::ssize_t j = 0; j < r.shape(1); ++j) {
        const long long v = r(i, j);
        if (v < -2147483647LL || v > 2147483647LL) CARPUS_THROW_INPUT(name, ": face ", i, ": vertex index ", v, " out of range");
        faces[static_cast<std::size_t>(i)].push_back(static_cast<int>(v));
      }
    }
    return faces;
  }
  if (!py::isinstance<py::sequence>(obj) || py::isinstance<py::str>(obj))
    CARPUS_THROW_INPUT(name, ": expected an (m, k) integer array or a list of index lists");
  for (const py::handle f : py::reinterpret_borrow<py::sequence>(obj)) {
    const std::size_t fi = faces.size();
    if (!py::isinstance<py::sequence>(f) && !py::isinstance<py::array>(f))
      CARPUS_THROW_INPUT(name, ": face ", fi, ": expected a sequence of vertex indices");
    std::vector<int> face;
    for (const py::handle v : f) face.push_back(index(v, fi));
    faces.push_back(std::move(face));
  }
  return faces;
}

py::array_t<double> toArray(const Eigen::MatrixX3d& M) {
  py::array_t<double> a({static_cast<py::ssize_t>(M.rows()), py::ssize_t{3}});
  auto r = a.mutable_unchecked<2>();
  for (Eigen::Index i = 0; i < M.rows(); ++i)
    for (int j = 0; j < 3; ++j) r(i, j) = M(i, j);
  return a;
}

py::array_t<double> toArray(const RowMatrixX3d& M) {
  py::array_t<double> a({static_cast<py::ssize_t>(M.rows()), py::ssize_t{3}});
  if (M.size() > 0) std::copy(M.data(), M.data() + M.size(), a.mutable_data());
  return a;
}

py::tuple surfacePointsToArrays(const std::vector<SurfacePoint>& points) {
  std::vector<int> q(points.size());
  std::vector<double> s(points.size()), t(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) {
    q[i] = points[i].quad;
    s[i] = points[i].s;
    t[i] = points[i].t;
  }
  return py::make_tuple(toArray(q), toArray(s), toArray(t));
}

py::list facesToList(const std::vector<std::vector<int>>& faces) {
  py::list out;
  for (const auto& f : faces) {
    py::list l;
    for (int v : f) l.append(v);
    out.append(l);
  }
  return out;
}

PolygonMesh meshArg(const py::handle& meshOrVertices, const py::handle& faces, const char* name) {
  if (py::isinstance<PolygonMesh>(meshOrVertices)) {
    if (!faces.is_none()) CARPUS_THROW_INPUT(name, ": faces given together with a Mesh");
    return meshOrVertices.cast<PolygonMesh>();
  }
  if (faces.is_none()) CARPUS_THROW_INPUT(name, ": expected a carpus.Mesh, or vertices and faces");
  PolygonMesh mesh;
  mesh.vertices = pointsArg(meshOrVertices, "vertices");
  mesh.faces = facesArg(faces, "faces");
  return mesh;
}

}  // namespace carpus::python

PYBIND11_MODULE(carpus, m) {
  namespace py = pybind11;
  using namespace carpus::python;
  m.doc() =
      "carpus: smooth C^k manifold surfaces of wrist bones, closest points, mesh/point-cloud I/O and\n"
      "wrist kinematics (submodule carpus.kinematics), surface fitting and phantoms (carpus.fit) and\n"
      "joint-space analysis (carpus.analysis).\n\n"
      "Units: lengths in mm, angles in radians unless a name says degrees. Arrays are numpy float64\n"
      "(points (n, 3)) and int32 (indices). Bad input raises carpus.InvalidInput (a ValueError) with\n"
      "the C++ library's message. See docs/python.md.";
  m.attr("__version__") = CARPUS_VERSION;

  static py::exception<carpus::InvalidInput> invalidInput(m, "InvalidInput", PyExc_ValueError);
  invalidInput.attr("__doc__") =
      "Input that violates a documented precondition (malformed file, NaN, bad topology, wrong array "
      "shape, ...). Subclass of ValueError; str(e) is the C++ message naming the element and value.";
  static py::exception<carpus::InternalError> internalError(m, "InternalError", PyExc_RuntimeError);
  internalError.attr("__doc__") = "An internal invariant of carpus failed (a bug in carpus, not in the input).";
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const carpus::InvalidInput& e) {
      invalidInput(e.what());
    } catch (const carpus::InternalError& e) {
      internalError(e.what());
    }
  });

  bindSurface(m);
#ifdef CARPUS_PYTHON_KINEMATICS
  py::module_ kin = m.def_submodule(
      "kinematics",
      "Wrist kinematics: rigid transforms (x' = R x + t, mm), helical axes, Cardan/ISB wrist angles,\n"
      "inertial frames of closed meshes and pose series files (carpus JSON, CSV, Motion files).\n"
      "Angles in radians. Pose convention: x_position = T x_reference. See docs/kinematics.md.");
  bindKinematics(kin);
  // `import carpus.kinematics` / `from carpus.kinematics import ...` for the extension submodule.
  py::module_::import("sys").attr("modules")["carpus.kinematics"] = kin;
  bindRegistration(kin);
#endif
#ifdef CARPUS_PYTHON_FIT
  py::module_ fit = m.def_submodule(
      "fit",
      "Fitting a manifold surface to a bone point cloud (fit_surface: alignment, then levels 1-3 of the\n"
      "hierarchical fit) and phantom bones with known ground truth (make_shape, sample_ct,\n"
      "phantom_generator). Lengths in mm. See docs/fit.md and docs/phantom.md.");
  bindFit(fit);
  py::module_::import("sys").attr("modules")["carpus.fit"] = fit;
#endif
#ifdef CARPUS_PYTHON_ANALYSIS
  py::module_ analysis = m.def_submodule(
      "analysis",
      "Joint-space analysis: bones (smooth surfaces or meshes), distance maps between posed bones,\n"
      "contact regions, closest pairs, scene files and the batch analysis with its report (the numbers\n"
      "of `carpus analyze`). Poses x_world = R x_bone + t (mm): RigidTransform or (4, 4) matrices.");
  bindAnalysis(analysis);
  py::module_::import("sys").attr("modules")["carpus.analysis"] = analysis;
#endif
#ifdef CARPUS_PYTHON_COHORT
  py::module_ cohort = m.def_submodule(
      "cohort",
      "Cohorts of many subjects: cohort files, one subject as the unit of work (run_subject), the cohort\n"
      "tables and shape statistics (summarize_cohort), the one-machine run (run_cohort, as `carpus cohort`)\n"
      "and the same on Dask distributed (run_dask). See docs/cohort.md.");
  py::module_::import("sys").attr("modules")["carpus.cohort"] = cohort;
  bindCohort(cohort);
#endif
}
