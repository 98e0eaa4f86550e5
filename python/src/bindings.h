// Shared helpers of the carpus Python bindings: argument conversion with carpus::InvalidInput errors
// (so that Python sees carpus.InvalidInput with a message naming the argument), and numpy output.
#pragma once

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <Eigen/Core>
#include <filesystem>
#include <string>
#include <vector>

#include "carpus/surface/error.h"
#include "carpus/surface/surface_point.h"
#include "carpus/surface/mesh.h"

namespace carpus::python {

namespace py = pybind11;

using RowMatrixX3d = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
using RowMatrixX3i = Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>;

/// An (n, 3) array of finite or non-finite doubles (any numeric dtype, any layout); throws
/// InvalidInput "<name>: expected an (n, 3) array, got shape (...)" otherwise.
Eigen::MatrixX3d pointsArg(const py::handle& obj, const char* name);
/// A (3,) vector.
Eigen::Vector3d vectorArg(const py::handle& obj, const char* name);
/// A (3, 3) or (4, 4) matrix.
Eigen::Matrix3d matrix3Arg(const py::handle& obj, const char* name);
Eigen::Matrix4d matrix4Arg(const py::handle& obj, const char* name);
/// Faces: an (m, k) integer array or a sequence of integer sequences (polygons of any degree).
std::vector<std::vector<int>> facesArg(const py::handle& obj, const char* name);
/// 1-D integer / real arrays (scalars count as length 1).
std::vector<long long> intsArg(const py::handle& obj, const char* name);
std::vector<double> realsArg(const py::handle& obj, const char* name);

/// A copy of M as a C-contiguous (n, 3) float64 array.
py::array_t<double> toArray(const Eigen::MatrixX3d& M);
py::array_t<double> toArray(const RowMatrixX3d& M);
/// A copy of a vector as a 1-D array.
template <typename T>
py::array_t<T> toArray(const std::vector<T>& v) {
  py::array_t<T> a(static_cast<py::ssize_t>(v.size()));
  auto r = a.template mutable_unchecked<1>();
  for (py::ssize_t i = 0; i < r.shape(0); ++i) r(i) = v[static_cast<std::size_t>(i)];
  return a;
}
/// Surface points as (quads (n,) int32, s (n,), t (n,)).
py::tuple surfacePointsToArrays(const std::vector<SurfacePoint>& points);
/// Faces as a list of lists of int.
py::list facesToList(const std::vector<std::vector<int>>& faces);

/// Filesystem path (str or os.PathLike) as a std::string.
inline std::string pathString(const std::filesystem::path& p) { return p.string(); }

/// A mesh from a carpus.Mesh, or from vertices + faces (+ optional normals).
PolygonMesh meshArg(const py::handle& meshOrVertices, const py::handle& faces, const char* name);

/// Surface continuity k: an int >= 1, math.inf or 'inf' (kSmoothInfinity).
int continuityArgument(const py::handle& k);

void bindSurface(py::module_& m);
void bindKinematics(py::module_& m);
/// carpus.kinematics.register_surface and its result type (kinematics submodule).
void bindRegistration(py::module_& m);
void bindFit(py::module_& m);
void bindAnalysis(py::module_& m);
void bindCohort(py::module_& m);

}  // namespace carpus::python
