// Python bindings of the rigid registration of a reference surface to a bone's points
// (carpus.kinematics.register_surface, RegistrationResult, RegistrationReference).
#include <algorithm>
#include <cctype>
#include <memory>

#include "bindings.h"
#include "carpus/kinematics/registration.h"
#include "carpus/kinematics/rigid_transform.h"
#include "carpus/surface/closest_point.h"
#include "carpus/surface/manifold_surface.h"

namespace carpus::python {

namespace {

using namespace pybind11::literals;
using namespace carpus::kinematics;

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

RobustLoss lossArg(const std::string& loss) {
  const std::string s = lower(loss);
  if (s == "none") return RobustLoss::None;
  if (s == "huber") return RobustLoss::Huber;
  if (s == "tukey") return RobustLoss::Tukey;
  CARPUS_THROW_INPUT("registration loss must be 'none', 'huber' or 'tukey', got '", loss, "'");
}

GlobalCheck checkArg(const std::string& check) {
  const std::string s = lower(check);
  if (s == "suspicious") return GlobalCheck::Suspicious;
  if (s == "all") return GlobalCheck::All;
  CARPUS_THROW_INPUT("registration global_check must be 'suspicious' or 'all', got '", check, "'");
}

py::array_t<double> mat4(const Eigen::Matrix4d& M) {
  py::array_t<double> a({py::ssize_t{4}, py::ssize_t{4}});
  auto r = a.mutable_unchecked<2>();
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) r(i, j) = M(i, j);
  return a;
}

py::dict resultDict(const RegistrationResult& r) {
  return py::dict("transform"_a = mat4(r.transform.toMatrix4()), "rms_mm"_a = r.rmsMm, "mean_mm"_a = r.meanMm,
                  "max_mm"_a = r.maxMm, "inlier_fraction"_a = r.inlierFraction, "sigma_mm"_a = r.sigmaMm,
                  "iterations"_a = r.iterations, "coarse_iterations"_a = r.coarseIterations,
                  "global_queries"_a = r.globalQueries, "status"_a = std::string(toString(r.status)),
                  "message"_a = r.message, "starts_tried"_a = r.startsTried, "refined_starts"_a = r.refinedStarts,
                  "distinct_solutions"_a = r.distinctSolutions, "best_start_rms_mm"_a = r.bestStartRmsMm,
                  "second_start_rms_mm"_a = r.secondStartRmsMm, "ambiguity_gap_mm"_a = r.ambiguityGapMm,
                  "ambiguity"_a = r.ambiguity, "rotation_sigma_deg"_a = r.rotationSigmaDeg,
                  "translation_sigma_mm"_a = r.translationSigmaMm,
                  "weakest_rotation_axis"_a = std::vector<double>{r.weakestRotationAxis.x(), r.weakestRotationAxis.y(),
                                                                  r.weakestRotationAxis.z()});
}

}  // namespace

void bindRegistration(py::module_& m) {
  py::class_<RegistrationResult>(
      m, "RegistrationResult",
      "Result of register_surface: transform T (RigidTransform, x_points = T x_reference), its (4, 4) matrix, "
      "rms_mm / mean_mm / max_mm of the inliers, inlier_fraction, sigma_mm, iterations, status, message, the "
      "multi-start fields (starts_tried, refined_starts, distinct_solutions, best/second_start_rms_mm, "
      "ambiguity_gap_mm, ambiguity) and per point residuals (signed, mm) and inliers.")
      .def_readonly("transform", &RegistrationResult::transform, "RigidTransform T: x_points = T x_reference.")
      .def_property_readonly("matrix", [](const RegistrationResult& r) { return mat4(r.transform.toMatrix4()); },
                             "(4, 4) homogeneous matrix of the transform.")
      .def_readonly("rms_mm", &RegistrationResult::rmsMm, "RMS distance of the inliers to T(surface), mm.")
      .def_readonly("mean_mm", &RegistrationResult::meanMm, "Mean |distance| of the inliers, mm.")
      .def_readonly("max_mm", &RegistrationResult::maxMm, "Max |distance| over the inliers, mm.")
      .def_readonly("inlier_fraction", &RegistrationResult::inlierFraction, "Inliers / points.")
      .def_readonly("sigma_mm", &RegistrationResult::sigmaMm, "Robust sigma of the residuals at the end, mm.")
      .def_readonly("iterations", &RegistrationResult::iterations, "Smooth-surface iterations.")
      .def_readonly("coarse_iterations", &RegistrationResult::coarseIterations, "Coarse iterations of the chosen start.")
      .def_readonly("global_queries", &RegistrationResult::globalQueries, "Global closest-point queries of the checks.")
      .def_readonly("status", &RegistrationResult::status,
                    "carpus.Status: Success, NoConvergence (after max_iterations) or NumericalIssue (the points "
                    "do not constrain all six degrees of freedom, or fewer than 6 inliers).")
      .def_readonly("message", &RegistrationResult::message, "What went wrong when status != Success.")
      .def_readonly("starts_tried", &RegistrationResult::startsTried, "Starts tried (1 with an initial transform).")
      .def_readonly("refined_starts", &RegistrationResult::refinedStarts, "Starts refined to the end.")
      .def_readonly("distinct_solutions", &RegistrationResult::distinctSolutions,
                    "Distinct local optima among the starts (1: all agreed).")
      .def_readonly("best_start_rms_mm", &RegistrationResult::bestStartRmsMm, "Trimmed RMS of the chosen solution, mm.")
      .def_readonly("second_start_rms_mm", &RegistrationResult::secondStartRmsMm,
                    "Trimmed RMS of the best distinct other solution, mm (0: none).")
      .def_readonly("ambiguity_gap_mm", &RegistrationResult::ambiguityGapMm,
                    "second_start_rms_mm - best_start_rms_mm, mm (0: no distinct second solution).")
      .def_readonly("ambiguity", &RegistrationResult::ambiguity,
                    "best / second start RMS in [0, 1]: near 1 two poses fit about equally well (check the result).")
      .def_readonly("rotation_sigma_deg", &RegistrationResult::rotationSigmaDeg,
                    "Standard deviation of the rotation about its least determined axis, degrees, from the inliers' "
                    "residuals as independent noise (a lower bound under model error; inf: unconstrained).")
      .def_property_readonly("weakest_rotation_axis", [](const RegistrationResult& r) {
            return std::vector<double>{r.weakestRotationAxis.x(), r.weakestRotationAxis.y(), r.weakestRotationAxis.z()};
          },
          "That axis (unit, points' frame).")
      .def_readonly("translation_sigma_mm", &RegistrationResult::translationSigmaMm,
                    "Standard deviation of the inliers' centroid along its least determined direction, mm.")
      .def_property_readonly("residuals", [](const RegistrationResult& r) {
            py::array_t<double> a(static_cast<py::ssize_t>(r.residuals.size()));
            if (r.residuals.size() > 0) std::copy(r.residuals.data(), r.residuals.data() + r.residuals.size(), a.mutable_data());
            return a;
          },
          "(n,) signed distance of every point to T(surface), mm (positive outside).")
      .def_property_readonly("inliers", [](const RegistrationResult& r) {
            py::array_t<bool> a(static_cast<py::ssize_t>(r.inliers.size()));
            for (std::size_t i = 0; i < r.inliers.size(); ++i) a.mutable_data()[i] = r.inliers[i] != 0;
            return a;
          },
          "(n,) bool: the final inlier flags.")
      .def("as_dict", &resultDict, "The scalar fields and the (4, 4) transform as a dict (status as a str).")
      .def("__repr__", [](const RegistrationResult& r) {
        return detail::concat("carpus.kinematics.RegistrationResult(status=", toString(r.status), ", rms_mm=", r.rmsMm,
                              ", angle_degrees=", r.transform.rotationAngle() * 57.29577951308232,
                              ", iterations=", r.iterations, ", ambiguity=", r.ambiguity, ")");
      });

  py::class_<RegistrationReference>(
      m, "RegistrationReference",
      "Per-surface preprocessing of register_surface, done once when one reference bone is registered to "
      "many scans: RegistrationReference(query: carpus.SurfaceQuery). Keeps the query alive; immutable.")
      .def(py::init([](const SurfaceQuery& q) {
             py::gil_scoped_release release;
             return std::make_unique<RegistrationReference>(q);
           }),
           py::arg("query"), py::keep_alive<1, 2>(), "RegistrationReference(query: carpus.SurfaceQuery)")
      .def_property_readonly("robust_radius_mm", &RegistrationReference::robustRadiusMm,
                             "Median distance of the tessellation vertices to their coordinate-wise median, mm.");

  m.def(
      "register_surface",
      [](const py::object& reference, const py::object& points, const py::object& init, double trim, int threads,
         int rollStarts, const std::string& loss, int maxIterations, const std::string& globalCheck,
         double maxScaleRatio, int resolution) {
        const Eigen::MatrixX3d X = pointsArg(points, "points");
        RegistrationOptions o;
        if (!init.is_none()) {
          if (py::isinstance<RigidTransform>(init))
            o.initialTransform = init.cast<RigidTransform>();
          else
            o.initialTransform = RigidTransform::fromMatrix4(matrix4Arg(init, "init"), "init");
        }
        o.trimFraction = trim;
        o.threads = threads;
        o.rollStarts = rollStarts;
        o.loss = lossArg(loss);
        o.maxIterations = maxIterations;
        o.globalCheck = checkArg(globalCheck);
        o.maxScaleRatio = maxScaleRatio;
        if (py::isinstance<RegistrationReference>(reference)) {
          const auto& R = reference.cast<const RegistrationReference&>();
          py::gil_scoped_release release;
          return registerSurface(R, X, o);
        }
        if (py::isinstance<SurfaceQuery>(reference)) {
          const auto& Q = reference.cast<const SurfaceQuery&>();
          py::gil_scoped_release release;
          return registerSurface(Q, X, o);
        }
        if (py::isinstance<ManifoldSurface>(reference)) {
          const ManifoldSurface S = reference.cast<ManifoldSurface>();
          py::gil_scoped_release release;
          SurfaceQueryOptions qo;
          qo.resolution = resolution;
          const SurfaceQuery Q(S, qo);
          return registerSurface(Q, X, o);
        }
        CARPUS_THROW_INPUT("register_surface: expected a carpus.ManifoldSurface, carpus.SurfaceQuery or "
                           "RegistrationReference as the reference, got ",
                           std::string(py::str(py::type::of(reference).attr("__name__"))));
      },
      py::arg("reference"), py::arg("points"), py::arg("init") = py::none(), py::arg("trim") = 0.9,
      py::arg("threads") = 0, py::kw_only(), py::arg("roll_starts") = 4, py::arg("loss") = "tukey",
      py::arg("max_iterations") = 50, py::arg("global_check") = "suspicious", py::arg("max_scale_ratio") = 4.0,
      py::arg("resolution") = 4,
      "register_surface(reference, points, init=None, trim=0.9, threads=0, *, roll_starts=4, loss='tukey',\n"
      "                 max_iterations=50, global_check='suspicious', max_scale_ratio=4, resolution=4)\n"
      "    -> RegistrationResult\n\n"
      "Rigid registration of a reference bone surface to the bone's points in another scan: T with points ~ "
      "T(surface), x_points = T x_reference (mm). reference: a ManifoldSurface (a SurfaceQuery is built with "
      "`resolution`), a SurfaceQuery, or a RegistrationReference (preprocessing shared over many scans). "
      "points: (n, 3) mm, n >= 6. init: initial T (RigidTransform or (4, 4) matrix); None: principal-axes "
      "multi-start (roll_starts rolls per long-axis direction). trim: trimmed-ICP fraction in (0, 1]; loss: "
      "'none', 'huber' or 'tukey'; global_check: 'suspicious' or 'all'. Raises InvalidInput for too few "
      "points, a non-finite row, bad options, a non-rigid init, or points more than max_scale_ratio times the "
      "surface's size. Check status and ambiguity of the result (docs/kinematics.md). Releases the GIL.");
}

}  // namespace carpus::python
