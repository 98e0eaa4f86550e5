// Python bindings of the fit layer (submodule carpus.fit): the hierarchical fit of a manifold surface
// to a point cloud, and the phantom bones with known ground truth (shapes, CT-style sampling,
// generator polyhedra, truth meshes).
#include <algorithm>
#include <cctype>

#include "bindings.h"
#include "carpus/fit/fit.h"
#include "carpus/fit/phantom.h"
#include "carpus/surface/allocator.h"
#include "carpus/surface/mesh_io.h"
#include "carpus/surface/polyhedron.h"

namespace carpus::python {

namespace {

using namespace pybind11::literals;
using namespace carpus::fit;

py::array_t<double> vec3(const Eigen::Vector3d& x) {
  py::array_t<double> a(3);
  for (int i = 0; i < 3; ++i) a.mutable_data()[i] = x[i];
  return a;
}

py::array_t<double> vectorToArray(const Eigen::VectorXd& v) {
  py::array_t<double> a(static_cast<py::ssize_t>(v.size()));
  if (v.size() > 0) std::copy(v.data(), v.data() + v.size(), a.mutable_data());
  return a;
}

py::array_t<int> intsToArray(const Eigen::VectorXi& v) {
  py::array_t<int> a(static_cast<py::ssize_t>(v.size()));
  if (v.size() > 0) std::copy(v.data(), v.data() + v.size(), a.mutable_data());
  return a;
}

/// A generator polyhedron: a Polyhedron, a Mesh, or a mesh file path.
Polyhedron generatorArg(const py::object& generator) {
  if (py::isinstance<Polyhedron>(generator)) return generator.cast<Polyhedron>();
  if (py::isinstance<PolygonMesh>(generator)) return Polyhedron::fromMesh(generator.cast<PolygonMesh>(), "generator");
  if (py::isinstance<py::str>(generator) || py::hasattr(generator, "__fspath__")) {
    const std::string path = pathString(generator.cast<std::filesystem::path>());
    py::gil_scoped_release release;
    return readPolyhedron(path);
  }
  CARPUS_THROW_INPUT("generator: expected a carpus.Polyhedron, a carpus.Mesh or a mesh file path, got ",
                     std::string(py::str(py::type::of(generator).attr("__name__"))));
}

Scheme schemeArg(const std::string& scheme) {
  std::string s = scheme;
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (s == "robust" || s == "sdm") return Scheme::Robust;
  if (s == "seed") return Scheme::Seed;
  CARPUS_THROW_INPUT("fit scheme must be 'robust' or 'seed', got '", scheme, "'");
}

py::dict levelDict(const LevelReport& r) {
  return py::dict("level"_a = r.level, "iterations"_a = r.iterations, "seconds"_a = r.seconds, "mean_mm"_a = r.meanMm,
                  "rms_mm"_a = r.rmsMm, "p95_mm"_a = r.p95Mm, "max_mm"_a = r.maxMm, "ci95_mm"_a = r.ci95Mm,
                  "patches_fitted"_a = r.patchesFitted);
}

py::dict resultDict(const FitResult& r) {
  py::list levels;
  for (const auto& l : r.levels) levels.append(levelDict(l));
  return py::dict("status"_a = std::string(toString(r.status)), "message"_a = r.message, "levels"_a = levels,
                  "final"_a = levelDict(r.final), "seconds"_a = r.seconds, "count"_a = r.distances.size(),
                  "uncovered_fraction"_a = r.uncoveredFraction, "uncovered_distance_mm"_a = r.uncoveredDistanceMm,
                  "warnings"_a = r.warnings, "gross_outliers"_a = r.grossOutliers.size(),
                  "gross_outlier_points"_a = r.grossOutliers);
}

py::dict landmarksDict(const std::vector<PhantomLandmark>& landmarks) {
  py::dict d;
  for (const auto& l : landmarks) d[py::str(l.name)] = vec3(l.position);
  return d;
}

}  // namespace

void bindFit(py::module_& m) {
  // ---- fit ---------------------------------------------------------------------------------------
  py::class_<LevelReport>(m, "LevelReport",
                          "Distances (mm) from the data points to the surface at the end of a fit level: "
                          "level (0 alignment, 1..3, or the final report), iterations, seconds, mean_mm, "
                          "rms_mm, p95_mm, max_mm, ci95_mm (half-width of the 95% confidence interval of the "
                          "mean), patches_fitted (level 3).")
      .def_readonly("level", &LevelReport::level, "0 = alignment, 1..3 = fit level (the final report: last level).")
      .def_readonly("iterations", &LevelReport::iterations, "Iterations of the level.")
      .def_readonly("seconds", &LevelReport::seconds, "Wall time of the level, s.")
      .def_readonly("mean_mm", &LevelReport::meanMm, "Mean unsigned distance, mm.")
      .def_readonly("rms_mm", &LevelReport::rmsMm, "RMS distance, mm.")
      .def_readonly("p95_mm", &LevelReport::p95Mm, "95th percentile of the distance, mm.")
      .def_readonly("max_mm", &LevelReport::maxMm, "Maximum distance, mm.")
      .def_readonly("ci95_mm", &LevelReport::ci95Mm, "Half-width of the 95% confidence interval of the mean, mm.")
      .def_readonly("patches_fitted", &LevelReport::patchesFitted, "Level 3: patches with enough data.")
      .def("as_dict", &levelDict, "The report as a dict (keys as the attributes).")
      .def("__repr__", [](const LevelReport& r) {
        return detail::concat("carpus.fit.LevelReport(level=", r.level, ", iterations=", r.iterations,
                              ", rms_mm=", r.rmsMm, ", max_mm=", r.maxMm, ")");
      });

  py::class_<FitResult>(m, "FitResult",
                        "Result of fit_surface: surface (ManifoldSurface), status (carpus.Status), message, "
                        "levels (list of LevelReport: alignment then one per fitted level), final (LevelReport "
                        "of the returned surface), distances ((n,) mm per data point), feet ((quads, s, t) "
                        "foot point per data point), seconds.")
      .def_readonly("surface", &FitResult::surface, "The fitted ManifoldSurface.")
      .def_readonly("status", &FitResult::status, "carpus.Status: Success, NoConvergence or NumericalIssue.")
      .def_readonly("message", &FitResult::message, "Explanation when status != Success (else empty).")
      .def_readonly("levels", &FitResult::levels, "List of LevelReport: alignment (level 0) then each fitted level.")
      .def_readonly("final", &FitResult::final, "LevelReport of the returned surface against all points.")
      .def_property_readonly("distances", [](const FitResult& r) { return vectorToArray(r.distances); },
                             "(n,) unsigned data-to-surface distance per point, mm (a copy).")
      .def_property_readonly(
          "feet",
          [](const FitResult& r) { return surfacePointsToArrays(r.feet); },
          "(quads (n,) int32, s (n,), t (n,)): the foot point of each data point on the surface.")
      .def_readonly("uncovered_fraction", &FitResult::uncoveredFraction,
                    "Fraction of the surface's area farther than uncovered_distance_mm from every data point.")
      .def_readonly("uncovered_distance_mm", &FitResult::uncoveredDistanceMm,
                    "8% of the bounding-box diagonal of the fitted data (without gross outliers), mm.")
      .def_readonly("warnings", &FitResult::warnings,
                    "List of str: e.g. more than 1% of the surface far from the data (missing data, or a "
                    "generator of the wrong topology), gross outliers left out, flat or collinear data.")
      .def_readonly("seconds", &FitResult::seconds, "Wall time of the fit, s.")
      .def_readonly("gross_outliers", &FitResult::grossOutliers,
                    "List of int: rows left out of the levels as gross outliers (gross_outlier_factor), ascending.")
      .def("as_dict", &resultDict,
           "Summary as a dict: status (str), message, levels (list of dicts), final (dict), seconds, count, "
           "uncovered_fraction, uncovered_distance_mm, warnings, gross_outliers (count), gross_outlier_points "
           "(the layout of `carpus fit --report`).")
      .def("__repr__", [](const FitResult& r) {
        return detail::concat("carpus.fit.FitResult(status=", toString(r.status), ", rms_mm=", r.final.rmsMm,
                              ", max_mm=", r.final.maxMm, ", points=", r.distances.size(), ")");
      });

  m.def(
      "fit_surface",
      [](const py::object& points, const py::object& generator, int levels, const std::string& scheme,
         const py::object& k, int threads, int refinement, bool align, int maxIterations, double tolerance,
         double boundaryWeight, const py::object& dataBoundary, bool shapePrior, int level3Iterations,
         double grossOutlierFactor) {
        const Eigen::MatrixX3d X = pointsArg(points, "points");
        const Polyhedron G = generatorArg(generator);
        FitOptions o;
        o.levels = levels;
        o.scheme = schemeArg(scheme);
        o.surface.k = continuityArgument(k);
        o.surface.levels = refinement;
        o.threads = threads;
        o.align = align;
        o.maxIterations = maxIterations;
        o.tolerance = tolerance;
        o.boundaryWeight = boundaryWeight;
        o.shapePrior = shapePrior;
        o.level3Iterations = level3Iterations;
        o.grossOutlierFactor = grossOutlierFactor;
        if (!dataBoundary.is_none()) o.dataBoundary = pointsArg(dataBoundary, "data_boundary");
        py::gil_scoped_release release;
        return fitSurface(X, G, o);
      },
      py::arg("points"), py::arg("generator"), py::arg("levels") = 3, py::arg("scheme") = "robust",
      py::arg("k") = 2, py::arg("threads") = 0, py::kw_only(), py::arg("refinement") = 1, py::arg("align") = true,
      py::arg("max_iterations") = 15, py::arg("tolerance") = 5e-3, py::arg("boundary_weight") = 0.01,
      py::arg("data_boundary") = py::none(), py::arg("shape_prior") = false, py::arg("level3_iterations") = 0,
      py::arg("gross_outlier_factor") = FitOptions{}.grossOutlierFactor,
      "fit_surface(points, generator, levels=3, scheme='robust', k=2, threads=0, *, refinement=1, align=True,\n"
      "            max_iterations=15, tolerance=5e-3, boundary_weight=0.01, data_boundary=None,\n"
      "            shape_prior=False, level3_iterations=0, gross_outlier_factor=20) -> FitResult\n\n"
      "Hierarchical fit of the manifold surface of `generator` (a Polyhedron, a Mesh or a mesh file) to "
      "`points` ((n, 3) mm, n >= 20): principal-axes + similarity-ICP alignment (align), then level 1 "
      "(generator vertices), 2 (manifold vertices), 3 (patch control points), each iterating closest-point "
      "projection and sparse least squares until |RMS change| < tolerance * RMS (at most max_iterations). "
      "scheme: 'robust' (global damped solves, Tukey weights) or 'seed' (the paper's per-patch fits); k: "
      "continuity C^k (int or math.inf); refinement: Catmull-Clark steps of the surface; threads: 0 = all "
      "cores. Open generators (robust scheme): boundary_weight pulls the surface's boundary to the nearest "
      "data (0 = off), or to data_boundary ((m, 3) mm: the data's own open boundary, e.g. "
      "the points of Mesh.boundary_vertices() of a cut mesh), which also guides the alignment. shape_prior: keep the generator's curvature where data are missing "
      "(robust scheme). level3_iterations > 0: level 3 takes at most that many iterations and then ends as "
      "converged. gross_outlier_factor: points farther from the aligned generator than this many times the median "
      "distance and than half the cloud's median radius are left out of the levels (at most 10% of the points; "
      "FitResult.gross_outliers lists them, final still counts them; 0 = off). Raises InvalidInput for bad input (too few points, a non-finite row, bad options); numerical "
      "trouble comes back as FitResult.status. Releases the GIL (docs/fit.md).");
  m.def(
      "distance_statistics", [](const py::object& d) {
        const std::vector<double> v = realsArg(d, "distances");
        return distanceStatistics(Eigen::Map<const Eigen::VectorXd>(v.data(), static_cast<Eigen::Index>(v.size())));
      },
      py::arg("distances"),
      "distance_statistics(distances (n,) mm) -> LevelReport: mean, rms, p95, max and ci95 of the distances.");

  m.def("retain_freed_memory", &retainFreedMemory,
        "retain_freed_memory() -> bool: tunes glibc's allocator for the whole process so that the per-iteration "
        "systems of a fit reuse freed memory instead of faulting in new pages (about 15% off a dense fit; the "
        "process then keeps its peak memory). The carpus tool does this itself; a script that runs many fits "
        "may call it once. False where the C library is not glibc (docs/fit.md).");

  // ---- phantoms -----------------------------------------------------------------------------------
  m.def("shape_names", &phantomShapeNames,
        "shape_names() -> list of str: the phantom bones make_shape accepts (scaphoid, lunate, capitate, torus, "
        "radius, triquetrum, pisiform, trapezium, trapezoid, hamate, ulna, metacarpal).");

  py::class_<PhantomShape>(
      m, "PhantomShape",
      "A phantom bone with known ground truth: a smooth implicit surface F(x) = 0 (F < 0 inside, mm; shape "
      "frame z proximal -> distal). Make with make_shape(name). docs/phantom.md.")
      .def_property_readonly("name", &PhantomShape::name, "Shape name.")
      .def_property_readonly("is_open", &PhantomShape::isOpen, "True for radius, ulna and metacarpal (cut ends).")
      .def_property_readonly("cut_height", &PhantomShape::cutHeight, "z of the cut plane (open shapes), else -inf.")
      .def_property_readonly("genus", &PhantomShape::genus, "Genus of the truth surface.")
      .def_property_readonly(
          "bounding_box",
          [](const PhantomShape& S) { return py::make_tuple(vec3(S.boundingBox().min()), vec3(S.boundingBox().max())); },
          "(min (3,), max (3,)): box containing the truth surface with a margin, mm.")
      .def_property_readonly(
          "parameters",
          [](const PhantomShape& S) {
            py::dict d;
            for (const auto& [k, v] : S.parameters()) d[py::str(k)] = v;
            return d;
          },
          "Shape parameters (name -> value, mm or degrees).")
      .def_property_readonly("landmarks", [](const PhantomShape& S) { return landmarksDict(S.landmarks()); },
                             "Named landmarks: dict name -> (3,) position on the truth surface, mm.")
      .def(
          "value",
          [](const PhantomShape& S, const py::object& points) {
            const Eigen::MatrixX3d X = pointsArg(points, "points");
            std::vector<double> v(static_cast<std::size_t>(X.rows()));
            for (Eigen::Index i = 0; i < X.rows(); ++i) v[static_cast<std::size_t>(i)] = S.value(X.row(i).transpose());
            return toArray(v);
          },
          py::arg("points"), "value(points (n, 3)) -> (n,): the implicit function F (< 0 inside, ~ signed distance near it).")
      .def(
          "signed_distance",
          [](const PhantomShape& S, const py::object& points) {
            const Eigen::MatrixX3d X = pointsArg(points, "points");
            if (!X.allFinite()) CARPUS_THROW_INPUT("signed_distance: points: non-finite coordinate");
            std::vector<double> v(static_cast<std::size_t>(X.rows()));
            {
              py::gil_scoped_release release;
              for (Eigen::Index i = 0; i < X.rows(); ++i)
                v[static_cast<std::size_t>(i)] = S.signedDistanceToTruth(X.row(i).transpose());
            }
            return toArray(v);
          },
          py::arg("points"),
          "signed_distance(points (n, 3)) -> (n,) array: exact signed distance to the truth surface (mm, < 0 "
          "inside; accurate to ~1e-12 mm).")
      .def(
          "support",
          [](const PhantomShape& S, const py::object& axis) {
            const Eigen::Vector3d a = vectorArg(axis, "axis");
            if (!(a.norm() > 0) || !a.allFinite()) CARPUS_THROW_INPUT("support: axis must be a finite non-zero vector");
            return S.support(a.normalized());
          },
          py::arg("axis"), "support(axis (3,)) -> float: max of unit(axis) . y over the truth surface, mm (to 1e-9).")
      .def("truth_mesh", &truthMesh, py::arg("spacing") = 0.25,
           "truth_mesh(spacing=0.25) -> Mesh: fine triangle mesh of the truth surface (marching tetrahedra on a "
           "spacing-mm grid, exact vertices, unit normals); spacing in [0.05, 5].")
      .def("__repr__", [](const PhantomShape& S) { return "carpus.fit.PhantomShape('" + S.name() + "')"; });

  m.def(
      "make_shape",
      [](const std::string& name, double scale, const py::object& proportions, unsigned long long seed, double amount) {
        ShapeVariation v;
        v.scale = scale;
        if (!proportions.is_none()) v.proportions = vectorArg(proportions, "proportions");
        v.seed = seed;
        v.amount = amount;
        return makeShape(name, v);
      },
      py::arg("name"), py::kw_only(), py::arg("scale") = 1.0, py::arg("proportions") = py::none(),
      py::arg("seed") = 0, py::arg("amount") = 0.1,
      "make_shape(name, *, scale=1, proportions=None, seed=0, amount=0.1) -> PhantomShape\n\n"
      "A phantom bone (names: shape_names()). scale: size factor; proportions: (3,) extra stretch of x, y, z "
      "in [0.5, 2]; seed != 0: a reproducible random instance with relative spread `amount`. Raises "
      "InvalidInput for an unknown name or an invalid variation.");
  m.def(
      "phantom_generator",
      [](const PhantomShape& S) { return Polyhedron::fromMesh(phantomGenerator(S), S.name() + " generator"); },
      py::arg("shape"),
      "phantom_generator(shape) -> Polyhedron: the coarse all-quad generator polyhedron of the shape type "
      "(vertices on the truth surface), for fit_surface or ManifoldSurface.from_generator.");
  m.def(
      "sample_ct",
      [](const PhantomShape& S, double sliceMm, double spacingMm, double noiseMm, unsigned long long seed,
         const py::object& rotation, const py::object& translation, const py::object& sliceOffset,
         double spuriousFraction, bool details) -> py::object {
        CtOptions o;
        o.sliceSpacing = sliceMm;
        o.contourSpacing = spacingMm;
        o.noiseSigma = noiseMm;
        o.seed = seed;
        if (!rotation.is_none()) o.rotation = matrix3Arg(rotation, "rotation");
        if (!translation.is_none()) o.translation = vectorArg(translation, "translation");
        if (!sliceOffset.is_none()) o.sliceOffset = sliceOffset.cast<double>();
        o.spuriousFraction = spuriousFraction;
        CtSampling r;
        {
          py::gil_scoped_release release;
          r = sampleCt(S, o);
        }
        if (!details) return toArray(r.points);
        return py::dict("points"_a = toArray(r.points), "clean_points"_a = toArray(r.cleanPoints),
                        "slice_index"_a = intsToArray(r.sliceIndex), "contour_index"_a = intsToArray(r.contourIndex),
                        "n_surface_points"_a = r.nSurfacePoints, "n_spurious_points"_a = r.nSpuriousPoints,
                        "slice_normal"_a = vec3(r.sliceNormal), "slice_positions"_a = toArray(r.slicePositions),
                        "n_contours"_a = r.nContours, "noise_floor"_a = r.noiseFloor,
                        "landmarks"_a = landmarksDict(r.landmarks));
      },
      py::arg("shape"), py::arg("slice_mm") = 1.0, py::arg("spacing_mm") = 0.1, py::arg("noise_mm") = 0.0,
      py::arg("seed") = 1, py::kw_only(), py::arg("rotation") = py::none(), py::arg("translation") = py::none(),
      py::arg("slice_offset") = py::none(), py::arg("spurious_fraction") = 0.0, py::arg("details") = false,
      "sample_ct(shape, slice_mm=1, spacing_mm=0.1, noise_mm=0, seed=1, *, rotation=None, translation=None,\n"
      "          slice_offset=None, spurious_fraction=0, details=False) -> (n, 3) points\n\n"
      "Samples the shape like a segmented CT scan: every contour of the surface in slice planes z = offset + "
      "k slice_mm (offset drawn from seed unless given), points every spacing_mm along the contours, "
      "Gaussian in-plane noise noise_mm, spurious interior points (fraction), then the rigid motion "
      "y = rotation x + translation ((3, 3), (3,) mm). Deterministic. details=True returns a dict: points, "
      "clean_points (before noise), slice_index, contour_index, n_surface_points, n_spurious_points, "
      "slice_normal, slice_positions, n_contours, noise_floor, landmarks (output frame). Raises InvalidInput "
      "for bad options.");
}

}  // namespace carpus::python
