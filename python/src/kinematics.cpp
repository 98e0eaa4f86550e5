// Python bindings of the kinematics layer (submodule carpus.kinematics): rigid transforms, helical axes,
// Cardan / wrist angles, inertial properties and frames, pose series and their files.
#include <algorithm>
#include <cctype>
#include <sstream>

#include "bindings.h"
#include "carpus/kinematics/cardan.h"
#include "carpus/kinematics/helical_axis.h"
#include "carpus/kinematics/inertial_frame.h"
#include "carpus/kinematics/pose_io.h"
#include "carpus/kinematics/rigid_transform.h"

namespace carpus::python {

namespace {

using namespace pybind11::literals;
using namespace carpus::kinematics;

py::array_t<double> vec(const Eigen::Vector3d& x) {
  py::array_t<double> a(3);
  for (int i = 0; i < 3; ++i) a.mutable_data()[i] = x[i];
  return a;
}

template <int N>
py::array_t<double> mat(const Eigen::Matrix<double, N, N>& M) {
  py::array_t<double> a({py::ssize_t{N}, py::ssize_t{N}});
  auto r = a.template mutable_unchecked<2>();
  for (int i = 0; i < N; ++i)
    for (int j = 0; j < N; ++j) r(i, j) = M(i, j);
  return a;
}

/// A RigidTransform, or a (4, 4) array validated by RigidTransform.fromMatrix4.
RigidTransform transformArg(const py::handle& obj, const char* name) {
  if (py::isinstance<RigidTransform>(obj)) return obj.cast<RigidTransform>();
  return RigidTransform::fromMatrix4(matrix4Arg(obj, name), name);
}

/// A (3, 3) rotation matrix, or the rotation of a RigidTransform.
Eigen::Matrix3d rotationArg(const py::handle& obj, const char* name) {
  if (py::isinstance<RigidTransform>(obj)) return obj.cast<RigidTransform>().rotation;
  return matrix3Arg(obj, name);
}

WristSide sideArg(const std::string& side) {
  std::string s = side;
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (s == "right" || s == "r") return WristSide::Right;
  if (s == "left" || s == "l") return WristSide::Left;
  CARPUS_THROW_INPUT("wrist side must be 'right' or 'left', got '", side, "'");
}

int axisArg(const py::handle& axis) {
  if (py::isinstance<py::str>(axis)) {
    const std::string a = axis.cast<std::string>();
    if (a == "x" || a == "X") return 0;
    if (a == "y" || a == "Y") return 1;
    if (a == "z" || a == "Z") return 2;
    CARPUS_THROW_INPUT("axis must be 0, 1, 2 or 'x', 'y', 'z', got '", a, "'");
  }
  const int v = axis.cast<int>();
  if (v < 0 || v > 2) CARPUS_THROW_INPUT("axis must be 0, 1, 2 or 'x', 'y', 'z', got ", v);
  return v;
}

PoseReadOptions readOptions(double rigidTolerance, bool projectToRotation) {
  PoseReadOptions o;
  o.rigidTolerance = rigidTolerance;
  o.projectToRotation = projectToRotation;
  return o;
}

py::dict helicalDict(const HelicalAxis& h) {
  return py::dict("angle"_a = h.angle, "angle_degrees"_a = h.angleDegrees(), "axis"_a = vec(h.axis),
                  "translation"_a = h.translation, "point"_a = vec(h.point), "axis_defined"_a = h.axisDefined);
}

std::string transformRepr(const RigidTransform& T) {
  std::ostringstream os;
  os.precision(6);
  const AngleAxis aa = rotationAngleAxis(T.rotation);
  os << "carpus.kinematics.RigidTransform(angle=" << radToDeg(aa.angle) << " deg, axis=(" << aa.axis[0] << ", "
     << aa.axis[1] << ", " << aa.axis[2] << "), translation=(" << T.translation[0] << ", " << T.translation[1]
     << ", " << T.translation[2] << ") mm)";
  return os.str();
}

constexpr const char* kReadOptionsDoc =
    " rigid_tolerance: rigidity tolerance of every matrix read (max |R R^T - I|, |det R - 1|, last row); "
    "project_to_rotation: replace each rotation read by the nearest rotation (SVD) after the check.";

}  // namespace

void bindKinematics(py::module_& m) {
  m.attr("RIGID_TOLERANCE") = kRigidTolerance;

  // ---- RigidTransform -----------------------------------------------------------------------------
  py::class_<RigidTransform>(
      m, "RigidTransform",
      "A rigid transform x' = R x + t (R a proper rotation, t in mm). Compose with `a @ b` (b first, then a). "
      "Functions taking a transform also accept a validated (4, 4) homogeneous matrix.")
      .def(py::init<>(), "RigidTransform(): the identity.")
      .def(py::init([](const py::object& rotation, const py::object& translation, double tolerance) {
             const Eigen::Vector3d t = translation.is_none() ? Eigen::Vector3d::Zero() : vectorArg(translation, "translation");
             return RigidTransform::fromRotationTranslation(matrix3Arg(rotation, "rotation"), t, "RigidTransform",
                                                            tolerance);
           }),
           py::arg("rotation"), py::arg("translation") = py::none(), py::kw_only(),
           py::arg("tolerance") = kRigidTolerance,
           "RigidTransform(rotation, translation=None, *, tolerance=1e-6): validated R (3, 3) and t (3,) mm; "
           "raises InvalidInput for NaN/inf, non-orthonormal R or det R != 1 (beyond the tolerance).")
      .def_static("identity", &RigidTransform::identity, "The identity transform.")
      .def_static(
          "from_matrix",
          [](const py::object& matrix, double tolerance, const std::string& context) {
            return RigidTransform::fromMatrix4(matrix4Arg(matrix, "matrix"), context, tolerance);
          },
          py::arg("matrix"), py::arg("tolerance") = kRigidTolerance, py::arg("context") = "",
          "RigidTransform.from_matrix(matrix, tolerance=1e-6, context='') from a (4, 4) [R t; 0 0 0 1] matrix "
          "(t in mm), validated; InvalidInput messages start with `context` and name the row.")
      .def_static(
          "from_rotation_translation",
          [](const py::object& R, const py::object& t, double tolerance, const std::string& context) {
            return RigidTransform::fromRotationTranslation(matrix3Arg(R, "rotation"), vectorArg(t, "translation"),
                                                           context, tolerance);
          },
          py::arg("rotation"), py::arg("translation"), py::arg("tolerance") = kRigidTolerance, py::arg("context") = "",
          "RigidTransform.from_rotation_translation(rotation (3, 3), translation (3,) mm, tolerance=1e-6, context='')")
      .def_property_readonly("rotation", [](const RigidTransform& T) { return mat<3>(T.rotation); },
                             "(3, 3) rotation matrix R (a copy).")
      .def_property_readonly("translation", [](const RigidTransform& T) { return vec(T.translation); },
                             "(3,) translation t, mm (a copy).")
      .def("to_matrix", [](const RigidTransform& T) { return mat<4>(T.toMatrix4()); },
           "(4, 4) homogeneous matrix [R t; 0 0 0 1].")
      .def_property_readonly("matrix", [](const RigidTransform& T) { return mat<4>(T.toMatrix4()); },
                             "(4, 4) homogeneous matrix (same as to_matrix()).")
      .def("inverse", &RigidTransform::inverse, "The inverse transform x = R^T (x' - t).")
      .def("compose", [](const RigidTransform& a, const py::object& b) { return a * transformArg(b, "other"); },
           py::arg("other"), "a.compose(b) == a @ b: apply b first, then a.")
      .def("__matmul__", [](const RigidTransform& a, const RigidTransform& b) { return a * b; }, py::is_operator())
      .def("__mul__", [](const RigidTransform& a, const RigidTransform& b) { return a * b; }, py::is_operator())
      .def(
          "apply",
          [](const RigidTransform& T, const py::object& points) -> py::object {
            const auto a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(points);
            if (a && a.ndim() == 1) return vec(T.apply(vectorArg(points, "point")));
            return toArray(T.applyToRows(pointsArg(points, "points")));
          },
          py::arg("points"), "apply(points): R p + t for a (3,) point or every row of an (n, 3) array (mm).")
      .def(
          "apply_to_vector",
          [](const RigidTransform& T, const py::object& vectors) -> py::object {
            const auto a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(vectors);
            if (a && a.ndim() == 1) return vec(T.applyToVector(vectorArg(vectors, "vector")));
            Eigen::MatrixX3d V = pointsArg(vectors, "vectors");
            V = V * T.rotation.transpose();
            return toArray(V);
          },
          py::arg("vectors"), "apply_to_vector(vectors): R v (no translation) for a (3,) vector or an (n, 3) array.")
      .def_property_readonly("rotation_angle", &RigidTransform::rotationAngle, "Rotation angle, radians, in [0, pi].")
      .def_property_readonly("rotation_angle_degrees", [](const RigidTransform& T) { return radToDeg(T.rotationAngle()); },
                             "Rotation angle, degrees, in [0, 180].")
      .def_property_readonly("rotation_axis", [](const RigidTransform& T) { return vec(T.rotationAxis()); },
                             "(3,) unit rotation axis (right-hand rule with rotation_angle); zeros for no rotation.")
      .def(
          "is_approx",
          [](const RigidTransform& a, const py::object& b, double rt, double tt) {
            return a.isApprox(transformArg(b, "other"), rt, tt);
          },
          py::arg("other"), py::arg("rotation_tolerance") = 1e-9, py::arg("translation_tolerance") = 1e-9,
          "Entry-wise comparison: |R - R'| <= rotation_tolerance and |t - t'| <= translation_tolerance (mm).")
      .def(py::pickle([](const RigidTransform& T) { return py::object(mat<4>(T.toMatrix4())); },
                      [](const py::object& M) {
                        const Eigen::Matrix4d A = matrix4Arg(M, "pickle");
                        RigidTransform T;
                        T.rotation = A.topLeftCorner<3, 3>();
                        T.translation = A.topRightCorner<3, 1>();
                        return T;
                      }))
      .def("__repr__", &transformRepr);

  m.def("nearest_rotation", [](const py::object& M, const std::string& context) {
          return mat<3>(nearestRotation(matrix3Arg(M, "matrix"), context));
        },
        py::arg("matrix"), py::arg("context") = "",
        "nearest_rotation(matrix (3, 3), context='') -> (3, 3): the rotation nearest in Frobenius norm (SVD). "
        "InvalidInput for NaN/inf or rank < 2.");
  m.def("project_to_rigid", [](const py::object& M, const std::string& context, double tolerance) {
          return projectToRigid(matrix4Arg(M, "matrix"), context, tolerance);
        },
        py::arg("matrix"), py::arg("context") = "", py::arg("tolerance") = kRigidTolerance,
        "project_to_rigid(matrix (4, 4), context='', tolerance=1e-6) -> RigidTransform: the 3x3 block projected "
        "to the nearest rotation, the translation kept (last row checked).");
  m.def("rotation_angle_axis", [](const py::object& R) {
          const AngleAxis aa = rotationAngleAxis(rotationArg(R, "rotation"));
          return py::make_tuple(aa.angle, vec(aa.axis));
        },
        py::arg("rotation"),
        "rotation_angle_axis(rotation (3, 3) or RigidTransform) -> (angle radians in [0, pi], axis (3,) unit or "
        "zeros).");
  m.def("rotation_from_angle_axis", [](const py::object& axis, double angle) {
          return mat<3>(rotationFromAngleAxis(vectorArg(axis, "axis"), angle));
        },
        py::arg("axis"), py::arg("angle"),
        "rotation_from_angle_axis(axis (3,), angle radians) -> (3, 3) (Rodrigues; the axis is normalised).");
  m.def("sclerp", [](const py::object& a, const py::object& b, double s) {
          return sclerp(transformArg(a, "from"), transformArg(b, "to"), s);
        },
        py::arg("start"), py::arg("end"), py::arg("s"),
        "sclerp(start, end, s) -> RigidTransform: screw interpolation (constant angular and translational "
        "velocity about/along the helical axis); s = 0 gives start, s = 1 end.");
  m.def("slerp_linear", [](const py::object& a, const py::object& b, double s) {
          return slerpLinear(transformArg(a, "from"), transformArg(b, "to"), s);
        },
        py::arg("start"), py::arg("end"), py::arg("s"),
        "slerp_linear(start, end, s) -> RigidTransform: slerp of the rotation, linear interpolation of the "
        "translation.");
  m.def("log_rigid", [](const py::object& T) {
          const Twist tw = logRigid(transformArg(T, "transform"));
          return py::make_tuple(vec(tw.omega), vec(tw.v));
        },
        py::arg("transform"),
        "log_rigid(transform) -> (omega (3,) rotation vector radians, v (3,) mm): twist coordinates, "
        "T = exp([omega, v]).");
  m.def("exp_twist", [](const py::object& omega, const py::object& v) {
          Twist tw;
          tw.omega = vectorArg(omega, "omega");
          tw.v = vectorArg(v, "v");
          return expTwist(tw);
        },
        py::arg("omega"), py::arg("v"), "exp_twist(omega (3,) radians, v (3,) mm) -> RigidTransform.");
  m.def("relative_pose", [](const py::object& a, const py::object& b) {
          return relativePose(transformArg(a, "pose_a"), transformArg(b, "pose_b"));
        },
        py::arg("pose_a"), py::arg("pose_b"),
        "relative_pose(pose_a, pose_b) -> A^-1 B: pose of bone B relative to bone A in one position.");
  m.def("relative_motion", [](const py::object& ai, const py::object& bi, const py::object& aj, const py::object& bj) {
          return relativeMotion(transformArg(ai, "pose_a_i"), transformArg(bi, "pose_b_i"), transformArg(aj, "pose_a_j"),
                                transformArg(bj, "pose_b_j"));
        },
        py::arg("pose_a_i"), py::arg("pose_b_i"), py::arg("pose_a_j"), py::arg("pose_b_j"),
        "relative_motion(pose_a_i, pose_b_i, pose_a_j, pose_b_j) -> motion of B relative to A (held fixed) from "
        "position i to position j, in reference-scan coordinates.");
  m.def("express_in_frame", [](const py::object& motion, const py::object& frame) {
          return expressInFrame(transformArg(motion, "motion"), transformArg(frame, "frame"));
        },
        py::arg("motion"), py::arg("frame"),
        "express_in_frame(motion, frame) -> frame^-1 @ motion @ frame (frame maps frame-local coordinates to the "
        "motion's coordinates).");

  // ---- helical axis -------------------------------------------------------------------------------
  py::class_<HelicalAxis>(m, "HelicalAxis",
                          "Helical axis (finite screw) of a rigid motion: T x = R (x - point) + point + "
                          "translation * axis, R a rotation by `angle` about `axis`.")
      .def_readonly("angle", &HelicalAxis::angle, "Rotation angle, radians, in [0, pi].")
      .def_property_readonly("angle_degrees", &HelicalAxis::angleDegrees, "Rotation angle, degrees.")
      .def_property_readonly("axis", [](const HelicalAxis& h) { return vec(h.axis); },
                             "(3,) unit direction (right-hand rule); for a pure translation its direction; zeros "
                             "for the identity.")
      .def_readonly("translation", &HelicalAxis::translation, "Translation along the axis, mm (may be negative).")
      .def_property_readonly("point", [](const HelicalAxis& h) { return vec(h.point); },
                             "(3,) least-norm point on the axis, mm; zeros when axis_defined is False.")
      .def_readonly("axis_defined", &HelicalAxis::axisDefined,
                    "True when angle >= min_angle_degrees: only then is `point` meaningful.")
      .def("as_dict", &helicalDict, "dict(angle, angle_degrees, axis, translation, point, axis_defined).")
      .def("motion", [](const HelicalAxis& h) { return screwMotion(h); }, "The screw motion of this axis.")
      .def("__repr__", [](const HelicalAxis& h) {
        return detail::concat("carpus.kinematics.HelicalAxis(angle=", radToDeg(h.angle), " deg, axis=(", h.axis[0], ", ",
                              h.axis[1], ", ", h.axis[2], "), translation=", h.translation, " mm, point=(", h.point[0],
                              ", ", h.point[1], ", ", h.point[2], "), axis_defined=", h.axisDefined ? "True" : "False", ")");
      });
  m.def("helical_axis", [](const py::object& motion, double minAngleDegrees) {
          HelicalAxisOptions o;
          o.minAngleDegrees = minAngleDegrees;
          return helicalAxis(transformArg(motion, "motion"), o);
        },
        py::arg("motion"), py::arg("min_angle_degrees") = 2.0,
        "helical_axis(motion, min_angle_degrees=2.0) -> HelicalAxis (angle radians, axis (3,), translation mm, "
        "point (3,) mm, axis_defined). `motion` is a RigidTransform or a (4, 4) matrix. Below "
        "min_angle_degrees the axis location is reported undefined.");
  m.def("axis_point_near", [](const HelicalAxis& h, const py::object& reference) {
          return vec(axisPointNear(h, vectorArg(reference, "reference")));
        },
        py::arg("axis"), py::arg("reference"),
        "axis_point_near(axis, reference (3,) mm) -> (3,): projection of `reference` onto the axis (zeros when "
        "the axis is undefined).");
  m.def("screw_motion", [](const HelicalAxis& h) { return screwMotion(h); }, py::arg("axis"),
        "screw_motion(axis: HelicalAxis) -> RigidTransform (inverse of helical_axis when axis_defined).");
  m.def("screw_motion", [](const py::object& axis, const py::object& point, double angle, double translation) {
          return screwMotion(vectorArg(axis, "axis"), vectorArg(point, "point"), angle, translation);
        },
        py::arg("axis"), py::arg("point"), py::arg("angle"), py::arg("translation") = 0.0,
        "screw_motion(axis (3,), point (3,) mm, angle radians, translation=0 mm) -> RigidTransform: rotation by "
        "`angle` about the line through `point` along `axis`, then `translation` along the axis.");

  // ---- Cardan / wrist angles ----------------------------------------------------------------------
  py::class_<CardanAngles>(m, "CardanAngles", "Angles of a rotation decomposed in an axis sequence.")
      .def_property_readonly("angles", [](const CardanAngles& c) { return vec(c.angles); },
                             "(3,) radians in sequence order: first and third in (-pi, pi], middle in "
                             "[-pi/2, pi/2] (Cardan) or [0, pi] (Euler).")
      .def_property_readonly("degrees", [](const CardanAngles& c) { return vec(c.angles * (180.0 / kPi)); },
                             "(3,) the angles in degrees.")
      .def_readonly("gimbal_lock", &CardanAngles::gimbalLock,
                    "Middle angle within the tolerance of the singular value: only first + third is determined "
                    "(third is then 0).")
      .def("__repr__", [](const CardanAngles& c) {
        return detail::concat("carpus.kinematics.CardanAngles(degrees=(", radToDeg(c.angles[0]), ", ", radToDeg(c.angles[1]),
                              ", ", radToDeg(c.angles[2]), "), gimbal_lock=", c.gimbalLock ? "True" : "False", ")");
      });
  m.def("decompose_rotation", [](const py::object& R, const std::string& order, double tol) {
          return decomposeRotation(rotationArg(R, "rotation"), order, tol);
        },
        py::arg("rotation"), py::arg("order") = "zxy", py::arg("gimbal_lock_tolerance") = 1e-6,
        "decompose_rotation(rotation (3, 3) or RigidTransform, order='zxy', gimbal_lock_tolerance=1e-6) -> "
        "CardanAngles. Intrinsic sequences: 'zxy' means R = Rz(a1) Rx(a2) Ry(a3). Any of the 12 sequences "
        "(all_axis_sequences()).");
  m.def("compose_rotation", [](const std::string& order, const py::object& angles) {
          return mat<3>(composeRotation(order, vectorArg(angles, "angles")));
        },
        py::arg("order"), py::arg("angles"),
        "compose_rotation(order, angles (3,) radians) -> (3, 3) R = R_a0(angles[0]) R_a1(angles[1]) R_a2(angles[2]).");
  m.def("elementary_rotation", [](const py::object& axis, double angle) { return mat<3>(elementaryRotation(axisArg(axis), angle)); },
        py::arg("axis"), py::arg("angle"),
        "elementary_rotation(axis (0/1/2 or 'x'/'y'/'z'), angle radians) -> (3, 3).");
  m.def("all_axis_sequences", [] {
          const auto& a = allAxisSequences();
          return std::vector<std::string>(a.begin(), a.end());
        },
        "The 12 sequences: xyz xzy yxz yzx zxy zyx (Cardan), xyx xzx yxy yzy zxz zyz (Euler).");

  py::class_<WristAngles>(m, "WristAngles",
                          "Wrist joint angles (ISB, Cardan zxy of the distal frame in the radius frame), radians.")
      .def_readonly("flexion", &WristAngles::flexion, "+ flexion / - extension, radians (about the radius Z axis).")
      .def_readonly("deviation", &WristAngles::deviation, "+ ulnar / - radial deviation, radians (floating axis).")
      .def_readonly("axial_rotation", &WristAngles::axialRotation, "+ pronation / - supination, radians (distal Y).")
      .def_readonly("gimbal_lock", &WristAngles::gimbalLock, "Deviation within the tolerance of +-90 degrees.")
      .def("degrees", [](const WristAngles& w) {
             return vec(Eigen::Vector3d(w.flexion, w.deviation, w.axialRotation) * (180.0 / kPi));
           },
           "(3,) (flexion, deviation, axial_rotation) in degrees.")
      .def("as_dict", [](const WristAngles& w, bool degrees) {
             const double f = degrees ? 180.0 / kPi : 1.0;
             return py::dict("flexion"_a = w.flexion * f, "deviation"_a = w.deviation * f,
                             "axial_rotation"_a = w.axialRotation * f, "gimbal_lock"_a = w.gimbalLock);
           },
           py::arg("degrees") = false, "dict(flexion, deviation, axial_rotation, gimbal_lock), radians or degrees.")
      .def("__repr__", [](const WristAngles& w) {
        return detail::concat("carpus.kinematics.WristAngles(flexion=", radToDeg(w.flexion), " deg, deviation=",
                              radToDeg(w.deviation), " deg, axial_rotation=", radToDeg(w.axialRotation), " deg)");
      });
  m.def("wrist_angles", [](const py::object& R, const std::string& side, double tol) {
          return wristAngles(rotationArg(R, "joint rotation"), sideArg(side), tol);
        },
        py::arg("joint_rotation"), py::arg("side") = "right", py::arg("gimbal_lock_tolerance") = 1e-6,
        "wrist_angles(joint_rotation (3, 3), side='right', gimbal_lock_tolerance=1e-6) -> WristAngles.\n"
        "wrist_angles(radius_pose, distal_pose, radius_frame, distal_frame, side='right', ...) -> WristAngles of "
        "joint_rotation(...). side 'left' negates deviation and axial rotation (anatomical signs).");
  m.def("wrist_angles", [](const py::object& rp, const py::object& dp, const py::object& rf, const py::object& df,
                           const std::string& side, double tol) {
          return wristAngles(transformArg(rp, "radius_pose"), transformArg(dp, "distal_pose"), transformArg(rf, "radius_frame"),
                             transformArg(df, "distal_frame"), sideArg(side), tol);
        },
        py::arg("radius_pose"), py::arg("distal_pose"), py::arg("radius_frame"), py::arg("distal_frame"),
        py::arg("side") = "right", py::arg("gimbal_lock_tolerance") = 1e-6);
  m.def("joint_rotation", [](const py::object& rp, const py::object& dp, const py::object& rf, const py::object& df) {
          return mat<3>(jointRotation(transformArg(rp, "radius_pose"), transformArg(dp, "distal_pose"),
                                      transformArg(rf, "radius_frame"), transformArg(df, "distal_frame")));
        },
        py::arg("radius_pose"), py::arg("distal_pose"), py::arg("radius_frame"), py::arg("distal_frame"),
        "joint_rotation(radius_pose, distal_pose, radius_frame, distal_frame) -> (3, 3): rotation of "
        "(radius_pose @ radius_frame)^-1 @ (distal_pose @ distal_frame).");

  // ---- inertial properties ------------------------------------------------------------------------
  py::class_<InertialProperties>(m, "InertialProperties",
                                 "Mass properties of the solid bounded by a closed mesh, unit density.")
      .def_readonly("volume", &InertialProperties::volume, "Volume, mm^3.")
      .def_property_readonly("centroid", [](const InertialProperties& p) { return vec(p.centroid); }, "(3,) mm.")
      .def_property_readonly("inertia", [](const InertialProperties& p) { return mat<3>(p.inertia); },
                             "(3, 3) inertia tensor about the centroid, mm^5.")
      .def_property_readonly("principal_moments", [](const InertialProperties& p) { return vec(p.principalMoments); },
                             "(3,) increasing principal moments, mm^5.")
      .def_property_readonly("axes", [](const InertialProperties& p) { return mat<3>(p.axes); },
                             "(3, 3) columns e1 e2 e3: principal axes (e1 smallest moment), right-handed, signs by "
                             "the third central moments.")
      .def_property_readonly("third_moments", [](const InertialProperties& p) { return vec(p.thirdMoments); },
                             "(3,) integral ((x - c) . e_i)^3 dV, mm^6.")
      .def_readonly("relative_moment_gap", &InertialProperties::relativeMomentGap,
                    "min (moment_{i+1} - moment_i) / moment_3: near 0 the axes are ill-defined.")
      .def_readonly("frame", &InertialProperties::frame,
                    "RigidTransform: rotation = axes, translation = centroid.")
      .def("__repr__", [](const InertialProperties& p) {
        return detail::concat("carpus.kinematics.InertialProperties(volume=", p.volume, " mm^3, centroid=(", p.centroid[0],
                              ", ", p.centroid[1], ", ", p.centroid[2], ") mm)");
      });
  m.def("inertial_properties", [](const py::object& mesh, const py::object& faces, const std::string& context) {
          return inertialProperties(meshArg(mesh, faces, "inertial_properties"), context);
        },
        py::arg("mesh"), py::arg("faces") = py::none(), py::arg("context") = "",
        "inertial_properties(mesh, faces=None, context='') -> InertialProperties of the solid bounded by a closed, "
        "outward-oriented mesh (a carpus.Mesh, or vertices (n, 3) mm with faces). InvalidInput for open, "
        "non-manifold, inverted or degenerate meshes (messages start with `context`).");
  m.def("frame_from_landmarks", [](const py::object& origin, const py::object& primary, const py::object& secondary,
                                   const py::object& primaryAxis, const py::object& secondaryAxis, const std::string& context) {
          return frameFromLandmarks(vectorArg(origin, "origin"), vectorArg(primary, "primary_point"),
                                    vectorArg(secondary, "secondary_point"), axisArg(primaryAxis), axisArg(secondaryAxis),
                                    context);
        },
        py::arg("origin"), py::arg("primary_point"), py::arg("secondary_point"), py::arg("primary_axis") = 0,
        py::arg("secondary_axis") = 1, py::arg("context") = "",
        "frame_from_landmarks(origin, primary_point, secondary_point, primary_axis=0, secondary_axis=1, context='') "
        "-> RigidTransform (columns = frame axes, translation = origin): axis `primary_axis` (0/1/2 or 'x'/'y'/'z') "
        "points from origin to primary_point, `secondary_axis` toward secondary_point (made perpendicular). "
        "Landmarks (3,) mm.");

  // ---- pose series --------------------------------------------------------------------------------
  py::class_<PoseSeries>(m, "PoseSeries",
                         "Poses of bones in wrist positions (bone -> position -> RigidTransform), names in insertion "
                         "order. x_position = T x_reference; the reference position's pose is the identity.")
      .def(py::init<std::string>(), py::arg("reference") = "reference",
           "PoseSeries(reference='reference'): empty series with the given reference position name.")
      .def_property("reference_position", &PoseSeries::referencePosition, &PoseSeries::setReferencePosition,
                    "Name of the reference position.")
      .def_property_readonly("bone_names", &PoseSeries::boneNames, "Bone names (list of str).")
      .def_property_readonly("position_names", &PoseSeries::positionNames,
                             "Added positions (list of str); the reference only if added.")
      .def("add_bone", &PoseSeries::addBone, py::arg("bone"), "Adds a bone name (no-op when present).")
      .def("add_position", &PoseSeries::addPosition, py::arg("position"), "Adds a position name (no-op when present).")
      .def(
          "set_pose",
          [](PoseSeries& P, const std::string& bone, const std::string& position, const py::object& pose) {
            P.setPose(bone, position, transformArg(pose, "pose"));
          },
          py::arg("bone"), py::arg("position"), py::arg("pose"),
          "set_pose(bone, position, pose): stores a RigidTransform or (4, 4) matrix (mm).")
      .def("pose", [](const PoseSeries& P, const std::string& b, const std::string& p) { return RigidTransform(P.pose(b, p)); },
           py::arg("bone"), py::arg("position"),
           "pose(bone, position) -> RigidTransform (a copy); InvalidInput for unknown names or a missing pose.")
      .def("has_bone", &PoseSeries::hasBone, py::arg("bone"))
      .def("has_position", &PoseSeries::hasPosition, py::arg("position"))
      .def("has_pose", &PoseSeries::hasPose, py::arg("bone"), py::arg("position"),
           "True when pose(bone, position) would succeed.")
      .def("has_stored_pose", &PoseSeries::hasStoredPose, py::arg("bone"), py::arg("position"))
      .def("relative_pose", &PoseSeries::relativePose, py::arg("moving"), py::arg("fixed"), py::arg("position"),
           "relative_pose(moving, fixed, position) -> pose(fixed)^-1 @ pose(moving).")
      .def("relative_motion", &PoseSeries::relativeMotion, py::arg("moving"), py::arg("fixed"), py::arg("start"),
           py::arg("end"),
           "relative_motion(moving, fixed, start, end) -> motion of `moving` relative to `fixed` (held in place) from "
           "position `start` to position `end`.")
      .def("__len__", &PoseSeries::size, "Number of stored poses.")
      .def("to_json", &posesToJson, "The carpus JSON text (format carpus-poses, version 1, mm).")
      .def("to_csv", [](const PoseSeries& P) {
             std::ostringstream os;
             writePosesCsv(os, P);
             return os.str();
           },
           "The CSV text (position,bone,m00..m23).")
      .def("motion_file_text", [](const PoseSeries& P, const std::string& position) {
             std::ostringstream os;
             writeMotionFile(os, P, position);
             return os.str();
           },
           py::arg("position"), "The Motion file text of one position (15 bones of motion_file_bones()).")
      .def("__repr__", [](const PoseSeries& P) {
        return detail::concat("carpus.kinematics.PoseSeries(", P.boneNames().size(), " bones, ", P.positionNames().size(),
                              " positions, ", P.size(), " poses, reference '", P.referencePosition(), "')");
      });

  m.def("read_poses_json", [](const std::filesystem::path& path, double tol, bool project) {
          return readPosesJson(pathString(path), readOptions(tol, project));
        },
        py::arg("path"), py::arg("rigid_tolerance") = kRigidTolerance, py::arg("project_to_rotation") = false,
        (std::string("read_poses_json(path, rigid_tolerance=1e-6, project_to_rotation=False) -> PoseSeries from a "
                     "carpus JSON file (errors name the file, bone and position).") + kReadOptionsDoc).c_str());
  m.def("parse_poses_json", [](const std::string& text, const std::string& source, double tol, bool project) {
          return parsePosesJson(text, source, readOptions(tol, project));
        },
        py::arg("text"), py::arg("source") = "<string>", py::arg("rigid_tolerance") = kRigidTolerance,
        py::arg("project_to_rotation") = false, "parse_poses_json(text, source='<string>', ...) -> PoseSeries.");
  m.def("write_poses_json", [](const std::filesystem::path& path, const PoseSeries& P) { writePosesJson(pathString(path), P); },
        py::arg("path"), py::arg("series"), "write_poses_json(path, series): carpus JSON, written atomically.");
  m.def("read_poses_csv", [](const std::filesystem::path& path, double tol, bool project) {
          return readPosesCsv(pathString(path), readOptions(tol, project));
        },
        py::arg("path"), py::arg("rigid_tolerance") = kRigidTolerance, py::arg("project_to_rotation") = false,
        (std::string("read_poses_csv(path, rigid_tolerance=1e-6, project_to_rotation=False) -> PoseSeries from a "
                     "CSV file ('# reference: name', header position,bone,m00..m23).") + kReadOptionsDoc).c_str());
  m.def("parse_poses_csv", [](const std::string& text, const std::string& source, double tol, bool project) {
          std::istringstream in(text);
          return parsePosesCsv(in, source, readOptions(tol, project));
        },
        py::arg("text"), py::arg("source") = "<string>", py::arg("rigid_tolerance") = kRigidTolerance,
        py::arg("project_to_rotation") = false, "parse_poses_csv(text, source='<string>', ...) -> PoseSeries.");
  m.def("write_poses_csv", [](const std::filesystem::path& path, const PoseSeries& P) { writePosesCsv(pathString(path), P); },
        py::arg("path"), py::arg("series"), "write_poses_csv(path, series): CSV file.");
  m.def("motion_file_bones", [] {
          const auto& b = motionFileBones();
          return std::vector<std::string>(b.begin(), b.end());
        },
        "The 15 bones of a Motion file, in file order: rad uln sca lun trq pis tpd tpm cap ham mc1 mc2 mc3 mc4 mc5.");
  m.def("read_motion_file", [](const std::filesystem::path& path, double tol, bool project) {
          return readMotionFile(pathString(path), readOptions(tol, project));
        },
        py::arg("path"), py::arg("rigid_tolerance") = kRigidTolerance, py::arg("project_to_rotation") = false,
        "read_motion_file(path, ...) -> list of 15 RigidTransform in motion_file_bones() order (x_position = R "
        "x_neutral + T, mm). Errors name the file, line, bone and row.");
  m.def("parse_motion_file", [](const std::string& text, const std::string& source, double tol, bool project) {
          std::istringstream in(text);
          return parseMotionFile(in, source, readOptions(tol, project));
        },
        py::arg("text"), py::arg("source") = "<string>", py::arg("rigid_tolerance") = kRigidTolerance,
        py::arg("project_to_rotation") = false, "parse_motion_file(text, source='<string>', ...) -> list of 15 RigidTransform.");
  m.def("add_motion_file", [](PoseSeries& P, const std::filesystem::path& path, const std::string& position, double tol,
                              bool project) { addMotionFile(P, pathString(path), position, readOptions(tol, project)); },
        py::arg("series"), py::arg("path"), py::arg("position"), py::arg("rigid_tolerance") = kRigidTolerance,
        py::arg("project_to_rotation") = false,
        "add_motion_file(series, path, position, ...): reads a Motion file into `series` under `position`.");
  m.def("write_motion_file", [](const std::filesystem::path& path, const PoseSeries& P, const std::string& position) {
          writeMotionFile(pathString(path), P, position);
        },
        py::arg("path"), py::arg("series"), py::arg("position"),
        "write_motion_file(path, series, position): the 15 poses of `position` (every Motion-file bone needs a pose) "
        "in shortest round-trip decimals, tab-separated.");
}

}  // namespace carpus::python
