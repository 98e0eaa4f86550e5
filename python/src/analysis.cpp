// Python bindings of the analysis layer (submodule carpus.analysis): bones (smooth or mesh), distance
// maps between posed bones, contact regions (linear and refined), closest pairs, scene files, the
// batch analysis and its report.
#include <cmath>
#include <limits>
#include <memory>

#include "bindings.h"
#include "carpus/analysis/batch.h"
#include "carpus/analysis/bone.h"
#include "carpus/analysis/joint_space.h"
#include "carpus/analysis/report.h"
#include "carpus/analysis/scene.h"
#include "carpus/kinematics/rigid_transform.h"

namespace carpus::python {

namespace {

using namespace pybind11::literals;
using namespace carpus::analysis;
using carpus::kinematics::RigidTransform;

constexpr double kInf = std::numeric_limits<double>::infinity();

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

py::array_t<int> trianglesToArray(const Eigen::MatrixX3i& F) {
  py::array_t<int> a({static_cast<py::ssize_t>(F.rows()), py::ssize_t{3}});
  auto r = a.mutable_unchecked<2>();
  for (Eigen::Index i = 0; i < F.rows(); ++i)
    for (int j = 0; j < 3; ++j) r(i, j) = F(i, j);
  return a;
}

Eigen::MatrixX3i trianglesArg(const py::handle& obj, const char* name) {
  const auto faces = facesArg(obj, name);
  Eigen::MatrixX3i F(static_cast<Eigen::Index>(faces.size()), 3);
  for (std::size_t i = 0; i < faces.size(); ++i) {
    if (faces[i].size() != 3) CARPUS_THROW_INPUT(name, ": face ", i, " has ", faces[i].size(), " vertices, expected 3");
    for (int j = 0; j < 3; ++j) F(static_cast<Eigen::Index>(i), j) = faces[i][static_cast<std::size_t>(j)];
  }
  return F;
}

Eigen::VectorXd distancesArg(const py::handle& obj, const char* name) {
  const std::vector<double> v = realsArg(obj, name);
  return Eigen::Map<const Eigen::VectorXd>(v.data(), static_cast<Eigen::Index>(v.size()));
}

/// A RigidTransform, a validated (4, 4) matrix, or None (identity).
RigidTransform poseArg(const py::handle& obj, const char* name) {
  if (obj.is_none()) return RigidTransform();
  if (py::isinstance<RigidTransform>(obj)) return obj.cast<RigidTransform>();
  return RigidTransform::fromMatrix4(matrix4Arg(obj, name), name);
}

/// `others`: a list of (Bone, pose) pairs; the bones are copied (cheap, shared) into `bones`, which
/// must stay alive while the PosedBones are used.
std::vector<PosedBone> othersArg(const py::handle& others, std::vector<Bone>& bones) {
  if (!py::isinstance<py::sequence>(others) || py::isinstance<py::str>(others))
    CARPUS_THROW_INPUT("others: expected a list of (Bone, pose) pairs");
  const auto seq = py::reinterpret_borrow<py::sequence>(others);
  bones.clear();
  bones.reserve(seq.size());
  std::vector<RigidTransform> poses;
  for (std::size_t i = 0; i < seq.size(); ++i) {
    const py::object item = seq[i];
    if (py::isinstance<Bone>(item)) {  // a bare bone: identity pose
      bones.push_back(item.cast<Bone>());
      poses.emplace_back();
      continue;
    }
    if (!py::isinstance<py::sequence>(item) || py::len(item) != 2 || !py::isinstance<Bone>(item[py::int_(0)]))
      CARPUS_THROW_INPUT("others: item ", i, ": expected a (Bone, pose) pair");
    bones.push_back(item[py::int_(0)].cast<Bone>());
    const std::string what = detail::concat("others[", i, "] pose");
    poses.push_back(poseArg(item[py::int_(1)], what.c_str()));
  }
  std::vector<PosedBone> out;
  for (std::size_t i = 0; i < bones.size(); ++i) out.push_back(PosedBone{&bones[i], poses[i]});
  return out;
}

py::dict footDict(const BoneFoot& f) {
  return py::dict("position"_a = vec3(f.position), "normal"_a = vec3(f.normal), "distance"_a = f.distance,
                  "signed_distance"_a = f.signedDistance, "quad"_a = f.site.quad, "s"_a = f.site.s, "t"_a = f.site.t,
                  "triangle"_a = f.triangle);
}

py::dict regionDict(const ContactRegion& r) {
  return py::dict("threshold_mm"_a = r.threshold, "area_mm2"_a = r.area, "centroid"_a = vec3(r.centroid),
                  "mean_distance_mm"_a = r.meanDistance);
}

py::object optionalDouble(const std::optional<double>& v) { return v ? py::object(py::float_(*v)) : py::object(py::none()); }

/// A ContactField with everything it points to: the two bones (shared copies) and the distance map.
struct PyContactField {
  Bone a, b;
  std::shared_ptr<const DistanceMap> map;
  std::unique_ptr<ContactField> field;
  PyContactField(const Bone& boneA, const RigidTransform& poseA, const Bone& boneB, const RigidTransform& poseB,
                 std::shared_ptr<const DistanceMap> m)
      : a(boneA), b(boneB), map(std::move(m)) {
    field = std::make_unique<ContactField>(PosedBone{&a, poseA}, PosedBone{&b, poseB}, *map);
  }
};

/// A scene analysis with the names of its scene, so that results can be given by name.
struct PySceneAnalysis {
  SceneAnalysis analysis;
  std::vector<std::string> bones, positions;
};

const SceneAnalysis& checkedAnalysis(const Scene& scene, const PySceneAnalysis& A) {
  if (A.positions != scene.positions || A.bones.size() != scene.bones.size())
    CARPUS_THROW_INPUT("the analysis does not belong to this scene (other positions or bones)");
  for (std::size_t i = 0; i < A.bones.size(); ++i)
    if (A.bones[i] != scene.bones[i].name()) CARPUS_THROW_INPUT("the analysis does not belong to this scene (bone ", i, ")");
  return A.analysis;
}

/// results[index] of an analysis of this scene; InvalidInput for an index out of range.
const PairResult& checkedResult(const Scene& scene, const PySceneAnalysis& A, int index) {
  const SceneAnalysis& R = checkedAnalysis(scene, A);
  if (index < 0 || index >= static_cast<int>(R.results.size()))
    CARPUS_THROW_INPUT("result index ", index, " out of range [0, ", R.results.size(), ")");
  return R.results[static_cast<std::size_t>(index)];
}

py::object distanceOrNone(double d) { return std::isfinite(d) ? py::object(py::float_(d)) : py::object(py::none()); }

py::dict pairResultDict(const PySceneAnalysis& A, const PairResult& r) {
  py::list contacts;
  for (std::size_t i = 0; i < r.contacts.size(); ++i) {
    py::dict c = regionDict(r.contacts[i]);
    c["centroid_in_a"] = i < r.centroidsInA.size() ? py::object(vec3(r.centroidsInA[i])) : py::object(py::none());
    contacts.append(c);
  }
  const auto& bones = A.bones;
  py::object map = r.map ? py::cast(std::const_pointer_cast<KeptMap>(r.map)) : py::object(py::none());
  return py::dict("position"_a = A.positions[static_cast<std::size_t>(r.position)], "position_index"_a = r.position,
                  "pair"_a = py::make_tuple(bones[static_cast<std::size_t>(r.a)], bones[static_cast<std::size_t>(r.b)]),
                  "a"_a = r.a, "b"_a = r.b, "min_distance_mm"_a = distanceOrNone(r.minimum.distance),
                  "closest_point_a"_a = vec3(r.minimum.onA), "closest_point_b"_a = vec3(r.minimum.onB),
                  "interpenetrating"_a = r.minimum.interpenetrating, "refined"_a = r.minimum.refined,
                  "penetrating_samples"_a = r.penetrating, "contacts"_a = contacts,
                  "threshold_for_target_mm"_a = optionalDouble(r.targetThreshold), "map"_a = map);
}

}  // namespace

void bindAnalysis(py::module_& m) {
  // ---- Bone ----------------------------------------------------------------------------------------
  py::class_<Bone>(
      m, "Bone",
      "A bone of a joint-space analysis: a smooth ManifoldSurface (exact answers on the smooth surface) or a "
      "triangle mesh (exact answers on its triangles), with sample points. Built once, shared (cheap to "
      "copy), thread-safe; all queries in the bone's own frame (mm).")
      .def_static(
          "from_surface",
          [](const std::string& name, const ManifoldSurface& surface, int resolution, int indexResolution) {
            BoneOptions o;
            o.resolution = resolution;
            o.indexResolution = indexResolution;
            py::gil_scoped_release release;
            return Bone::fromSurface(name, surface, o);
          },
          py::arg("name"), py::arg("surface"), py::arg("resolution") = 8, py::arg("index_resolution") = 4,
          "Bone.from_surface(name, surface, resolution=8, index_resolution=4) -> Bone\n\n"
          "A smooth bone: samples are the vertices of a tessellation with `resolution` cells per quad side; "
          "index_resolution: cells per quad side of the closest-point index. Raises InvalidInput for a bad "
          "resolution (the message names the bone).")
      .def_static(
          "from_mesh",
          [](const std::string& name, const py::object& vertices, const py::object& faces) {
            const PolygonMesh mesh = meshArg(vertices, faces, "Bone.from_mesh");
            py::gil_scoped_release release;
            return Bone::fromMesh(name, mesh);
          },
          py::arg("name"), py::arg("vertices"), py::arg("faces") = py::none(),
          "Bone.from_mesh(name, vertices, faces=None) -> Bone\n\n"
          "A mesh bone from a carpus.Mesh, or vertices (n, 3) mm and faces (polygons, fan-triangulated); "
          "sampled at its vertices. Raises InvalidInput for an empty or broken mesh.")
      .def_property_readonly("name", &Bone::name, "Bone name.")
      .def_property_readonly("is_smooth", &Bone::isSmooth, "True for a bone from a surface.")
      .def_property_readonly("samples", [](const Bone& b) { return toArray(b.samples()); },
                             "(n, 3) sample points, bone frame, mm (a copy).")
      .def_property_readonly("normals", [](const Bone& b) { return toArray(b.sampleNormals()); },
                             "(n, 3) unit outward normals of the samples.")
      .def_property_readonly("triangles", [](const Bone& b) { return trianglesToArray(b.triangles()); },
                             "(m, 3) int32 triangles over the samples (outward).")
      .def_property_readonly(
          "sample_sites",
          [](const Bone& b) { return surfacePointsToArrays(b.sampleSites()); },
          "Smooth bones: (quads, s, t) surface point of every sample; empty arrays for mesh bones.")
      .def_property_readonly(
          "bounds", [](const Bone& b) { return py::make_tuple(vec3(b.bounds().min()), vec3(b.bounds().max())); },
          "(min (3,), max (3,)): bounding box of the samples widened by the tessellation error, mm.")
      .def_property_readonly(
          "surface",
          [](const Bone& b) -> py::object {
            return b.surface() ? py::cast(ManifoldSurface(*b.surface())) : py::object(py::none());
          },
          "The smooth surface (a copy), or None for a mesh bone.")
      .def_property_readonly("tessellation_error", &Bone::tessellationError,
                             "Bound of the distance between the sample triangles and the exact surface, mm (0 for meshes).")
      .def(
          "closest_point",
          [](const Bone& b, const py::object& x, double maxDistance) -> py::object {
            const Eigen::Vector3d p = vectorArg(x, "point");
            std::optional<BoneFoot> f;
            {
              py::gil_scoped_release release;
              f = b.closestPoint(p, maxDistance);
            }
            return f ? py::object(footDict(*f)) : py::object(py::none());
          },
          py::arg("point"), py::arg("max_distance") = kInf,
          "closest_point(point (3,), max_distance=inf) -> dict or None: exact closest point of the bone (bone "
          "frame): position, normal, distance, signed_distance (< 0 inside), quad, s, t (smooth bones), "
          "triangle (mesh bones); None beyond max_distance mm.")
      .def(
          "intersect",
          [](const Bone& b, const py::object& origin, const py::object& direction, double tMin, double tMax) {
            const auto t = b.intersect(vectorArg(origin, "origin"), vectorArg(direction, "direction"), tMin, tMax);
            return optionalDouble(t);
          },
          py::arg("origin"), py::arg("direction"), py::arg("t_min") = 0.0, py::arg("t_max") = kInf,
          "intersect(origin, direction, t_min=0, t_max=inf) -> float or None: ray parameter (mm along the unit "
          "direction) of the first hit with the exact surface.")
      .def("__repr__", [](const Bone& b) {
        return detail::concat("carpus.analysis.Bone('", b.name(), "', ", b.isSmooth() ? "smooth" : "mesh", ", ",
                              b.samples().rows(), " samples)");
      });

  // ---- distance maps -------------------------------------------------------------------------------
  py::class_<DistanceMap, std::shared_ptr<DistanceMap>>(
      m, "DistanceMap",
      "Distance map of bone A against other bones (world frame of the poses, mm): points, normals (A's "
      "samples), distance (signed, < 0 inside the other bone, inf beyond max_distance), nearest (index into "
      "`others`, -1 far), closest (point on that bone), normal_distance (along A's normal, with "
      "along_normal), penetrating, max_distance. Array properties are copies.")
      .def_property_readonly("points", [](const DistanceMap& d) { return toArray(d.points); }, "(n, 3) A's samples, world frame.")
      .def_property_readonly("normals", [](const DistanceMap& d) { return toArray(d.normals); }, "(n, 3) unit outward normals, world frame.")
      .def_property_readonly("distance", [](const DistanceMap& d) { return vectorToArray(d.distance); },
                             "(n,) signed distance to the nearest other bone, mm; < 0 inside it; inf when far.")
      .def_property_readonly("nearest", [](const DistanceMap& d) { return intsToArray(d.nearest); },
                             "(n,) int32 index into `others` of the nearest bone, -1 when far.")
      .def_property_readonly("closest", [](const DistanceMap& d) { return toArray(d.closest); },
                             "(n, 3) closest point on the nearest bone, world frame (the sample itself when far).")
      .def_property_readonly("normal_distance", [](const DistanceMap& d) { return vectorToArray(d.normalDistance); },
                             "(n,) with along_normal: distance of the first hit along +normal (< 0: along -normal from "
                             "inside), inf none; empty otherwise.")
      .def_readonly("penetrating", &DistanceMap::penetrating, "Samples with distance < 0.")
      .def_readonly("max_distance", &DistanceMap::maxDistance, "The cut-off used, mm.")
      .def("__len__", [](const DistanceMap& d) { return d.distance.size(); })
      .def("__repr__", [](const DistanceMap& d) {
        double mn = kInf;
        for (Eigen::Index i = 0; i < d.distance.size(); ++i) mn = std::min(mn, d.distance[i]);
        return detail::concat("carpus.analysis.DistanceMap(", d.distance.size(), " samples, min ", mn,
                              " mm, penetrating ", d.penetrating, ")");
      });

  py::class_<KeptMap, std::shared_ptr<KeptMap>>(
      m, "KeptMap",
      "What analyze_scene keeps of a pair's distance map (results[k]['map']): distance (per sample of bone a, "
      "signed, inf beyond max_distance), normal_distance (when the scene asks for it), near_samples (samples "
      "within the cut-off, ascending) and near_closest (their closest points on bone b, world frame). "
      "expand_map(scene, analysis, k) gives the full DistanceMap. Array properties are copies.")
      .def_property_readonly("distance", [](const KeptMap& k) { return vectorToArray(k.distance); },
                             "(n,) signed distance to bone b, mm; < 0 inside it; inf when far.")
      .def_property_readonly("normal_distance", [](const KeptMap& k) { return vectorToArray(k.normalDistance); },
                             "(n,) distance along a's normal (with the scene's along_normal); empty otherwise.")
      .def_property_readonly("near_samples",
                             [](const KeptMap& k) {
                               return intsToArray(Eigen::Map<const Eigen::VectorXi>(k.nearSamples.data(),
                                                                                    static_cast<Eigen::Index>(k.nearSamples.size())));
                             },
                             "(m,) int32 indices of the samples within the cut-off.")
      .def_property_readonly("near_closest", [](const KeptMap& k) { return toArray(k.nearClosest); },
                             "(m, 3) closest point on bone b of each near sample, world frame.")
      .def_readonly("penetrating", &KeptMap::penetrating, "Samples with distance < 0.")
      .def_readonly("max_distance", &KeptMap::maxDistance, "The cut-off used, mm.")
      .def_property_readonly("nbytes", &KeptMap::bytes, "Bytes of its arrays.")
      .def("__len__", [](const KeptMap& k) { return k.distance.size(); })
      .def("__repr__", [](const KeptMap& k) {
        return detail::concat("carpus.analysis.KeptMap(", k.distance.size(), " samples, ", k.nearSamples.size(),
                              " within ", k.maxDistance, " mm)");
      });

  m.def(
      "distance_map",
      [](const Bone& a, const py::object& poseA, const py::object& others, double maxDistance, bool alongNormal,
         int threads) {
        std::vector<Bone> bones;
        const std::vector<PosedBone> posed = othersArg(others, bones);
        const PosedBone A{&a, poseArg(poseA, "pose_a")};
        DistanceMapOptions o;
        o.maxDistance = maxDistance;
        o.alongNormal = alongNormal;
        o.threads = threads;
        py::gil_scoped_release release;
        return std::make_shared<DistanceMap>(distanceMap(A, posed, o));
      },
      py::arg("bone_a"), py::arg("pose_a"), py::arg("others"), py::arg("max_distance") = 5.0,
      py::arg("along_normal") = false, py::arg("threads") = 0,
      "distance_map(bone_a, pose_a, others, max_distance=5.0, along_normal=False, threads=0) -> DistanceMap\n\n"
      "Signed distance from every sample of bone_a (in pose_a: RigidTransform, (4, 4) matrix or None for the "
      "identity; x_world = R x_bone + t) to the nearest of `others`, a list of (Bone, pose) pairs, on their "
      "exact surfaces, in double. Beyond max_distance (mm, may be math.inf) a sample is 'far' (inf). "
      "along_normal: also the distance along A's outward normals. Parallel (threads, 0 = all cores), results "
      "independent of it; releases the GIL. Raises InvalidInput for an empty `others` or max_distance <= 0.");

  py::class_<ContactRegion>(m, "ContactRegion",
                            "A contact region: threshold (mm), area (mm^2, 0 = no contact), centroid (area-weighted, "
                            "world frame), mean_distance (area-weighted mean distance over the region, mm).")
      .def_readonly("threshold", &ContactRegion::threshold, "Threshold, mm.")
      .def_readonly("area", &ContactRegion::area, "Area, mm^2.")
      .def_property_readonly("centroid", [](const ContactRegion& r) { return vec3(r.centroid); },
                             "(3,) area-weighted centroid, world frame (zeros when the area is 0).")
      .def_readonly("mean_distance", &ContactRegion::meanDistance, "Area-weighted mean distance, mm.")
      .def("as_dict", &regionDict, "dict(threshold_mm, area_mm2, centroid, mean_distance_mm).")
      .def("__repr__", [](const ContactRegion& r) {
        return detail::concat("carpus.analysis.ContactRegion(threshold=", r.threshold, " mm, area=", r.area, " mm^2)");
      });

  m.def(
      "contact_region",
      [](const py::object& V, const py::object& F, const py::object& d, double threshold, double farValue) {
        const Eigen::MatrixX3d P = pointsArg(V, "V");
        const Eigen::MatrixX3i T = trianglesArg(F, "F");
        const Eigen::VectorXd D = distancesArg(d, "d");
        return contactRegion(P, T, D, threshold, farValue);
      },
      py::arg("V"), py::arg("F"), py::arg("d"), py::arg("threshold"), py::arg("far_value") = kInf,
      "contact_region(V, F, d, threshold, far_value=inf) -> ContactRegion\n\n"
      "The part of the triangles (V (n, 3) world vertices, F (m, 3)) where the per-vertex distance d (n,), "
      "interpolated linearly, is below `threshold` (finite, mm): triangles clipped at the iso-line. Non-finite "
      "d counts as far_value. E.g. contact_region(map.points, bone.triangles, map.distance, 1.0, "
      "map.max_distance).");
  m.def(
      "threshold_for_area",
      [](const py::object& V, const py::object& F, const py::object& d, double targetArea, double farValue, double lo,
         double hi) {
        return optionalDouble(thresholdForArea(pointsArg(V, "V"), trianglesArg(F, "F"), distancesArg(d, "d"),
                                               targetArea, farValue, lo, hi));
      },
      py::arg("V"), py::arg("F"), py::arg("d"), py::arg("target_area"), py::arg("far_value") = kInf,
      py::arg("lo") = 0.0, py::arg("hi") = 3.0,
      "threshold_for_area(V, F, d, target_area, far_value=inf, lo=0, hi=3) -> float or None: the threshold in "
      "[lo, hi] whose linear contact area equals target_area (mm^2; bisection to 1e-6 mm); None when even hi "
      "gives less.");

  py::class_<PyContactField>(
      m, "ContactField",
      "ContactField(bone_a, pose_a, bone_b, pose_b, map): the distance field of `map` (A against B only) over "
      "A's sample triangles, refined where the iso-line crosses (exact distances at edge midpoints, quadratic "
      "interpolation, 4^3 sub-grid): contact areas with O(h^3) iso-line error. Keeps the bones and the map "
      "alive. Caches midpoint distances: not for concurrent use from several threads.")
      .def(py::init([](const Bone& a, const py::object& poseA, const Bone& b, const py::object& poseB,
                       std::shared_ptr<DistanceMap> map) {
             if (!map) CARPUS_THROW_INPUT("contact field: map is None");
             return std::make_unique<PyContactField>(a, poseArg(poseA, "pose_a"), b, poseArg(poseB, "pose_b"),
                                                     std::const_pointer_cast<const DistanceMap>(map));
           }),
           py::arg("bone_a"), py::arg("pose_a"), py::arg("bone_b"), py::arg("pose_b"), py::arg("map"),
           "ContactField(bone_a, pose_a, bone_b, pose_b, map: DistanceMap of bone_a against [(bone_b, pose_b)])")
      .def("region", [](const PyContactField& f, double threshold) { return f.field->region(threshold); },
           py::arg("threshold"), "region(threshold mm) -> ContactRegion (refined).")
      .def(
          "threshold_for_area",
          [](const PyContactField& f, double area, double lo, double hi) {
            return optionalDouble(f.field->thresholdForArea(area, lo, hi));
          },
          py::arg("target_area"), py::arg("lo") = 0.0, py::arg("hi") = 3.0,
          "threshold_for_area(target_area mm^2, lo=0, hi=3) -> float or None: threshold in [lo, hi] (bisection "
          "to 1e-6 mm) whose refined area equals the target; None if unreachable.")
      .def_property_readonly("midpoint_queries", [](const PyContactField& f) { return f.field->midpointQueries(); },
                             "Exact distance queries made so far for edge midpoints.")
      .def_property_readonly("map", [](const PyContactField& f) { return std::const_pointer_cast<DistanceMap>(f.map); },
                             "The distance map.");

  py::class_<ClosestPair>(m, "ClosestPair",
                          "Closest pair of points of two posed bones: distance (mm; < 0: the deepest sample of A "
                          "inside B), on_a, on_b (world frame), interpenetrating, refined (alternating projection "
                          "converged), iterations.")
      .def_readonly("distance", &ClosestPair::distance, "mm; inf when the bones are farther than the map's cut-off.")
      .def_property_readonly("on_a", [](const ClosestPair& c) { return vec3(c.onA); }, "(3,) point on A, world frame.")
      .def_property_readonly("on_b", [](const ClosestPair& c) { return vec3(c.onB); }, "(3,) point on B, world frame.")
      .def_readonly("interpenetrating", &ClosestPair::interpenetrating, "A sample of A lies inside B.")
      .def_readonly("refined", &ClosestPair::refined, "Alternating projections between the exact surfaces converged.")
      .def_readonly("iterations", &ClosestPair::iterations, "Alternating-projection iterations.")
      .def("__repr__", [](const ClosestPair& c) {
        return detail::concat("carpus.analysis.ClosestPair(distance=", c.distance, " mm, refined=", c.refined, ")");
      });

  m.def(
      "closest_pair",
      [](const Bone& a, const py::object& poseA, const Bone& b, const py::object& poseB, const py::object& map,
         double maxDistance, int threads) {
        const PosedBone A{&a, poseArg(poseA, "pose_a")}, B{&b, poseArg(poseB, "pose_b")};
        if (!map.is_none()) {
          const auto M = map.cast<std::shared_ptr<DistanceMap>>();
          py::gil_scoped_release release;
          return closestPair(A, B, *M);
        }
        DistanceMapOptions o;
        o.maxDistance = maxDistance;
        o.threads = threads;
        py::gil_scoped_release release;
        const DistanceMap M = distanceMap(A, {B}, o);
        return closestPair(A, B, M);
      },
      py::arg("bone_a"), py::arg("pose_a"), py::arg("bone_b"), py::arg("pose_b"), py::arg("map") = py::none(),
      py::arg("max_distance") = 5.0, py::arg("threads") = 0,
      "closest_pair(bone_a, pose_a, bone_b, pose_b, map=None, max_distance=5.0, threads=0) -> ClosestPair\n\n"
      "From the sample of `map` (a DistanceMap of A against B only; computed with max_distance when None) "
      "nearest to B: alternating closest-point projections between both exact surfaces. With "
      "interpenetration, the deepest sample and its foot; infinite distance when farther than the cut-off.");

  // ---- scenes and the batch ---------------------------------------------------------------------------
  py::class_<Scene>(
      m, "Scene",
      "A joint-space scene: bones, positions, poses[p][b] (RigidTransform of bone b in position p), pairs "
      "(bone indices, measured on the first), thresholds (mm), target_area (mm^2 or None), max_distance, "
      "along_normal, auto_pairs / auto_pair_distance, warnings. Read with read_scene, or build: Scene() and "
      "assign the fields (lists are copied in and out).")
      .def(py::init<>(), "An empty scene (assign bones, positions, poses, pairs, then validate()).")
      .def_readwrite("bones", &Scene::bones, "List of Bone (distinct names).")
      .def_readwrite("positions", &Scene::positions, "Position names, in file order.")
      .def_readwrite("poses", &Scene::poses, "poses[p][b]: RigidTransform of bone b in position p.")
      .def_readwrite("pairs", &Scene::pairs, "List of (a, b) bone indices; empty with auto_pairs.")
      .def_readwrite("auto_pairs", &Scene::autoPairs, "Find pairs by proximity.")
      .def_readwrite("auto_pair_distance", &Scene::autoPairDistance, "mm: auto pairs closer than this somewhere.")
      .def_readwrite("thresholds", &Scene::thresholds, "Contact thresholds, mm.")
      .def_readwrite("target_area", &Scene::targetArea, "mm^2: also report the threshold giving this area (or None).")
      .def_readwrite("max_distance", &Scene::maxDistance, "Distance-map cut-off, mm.")
      .def_readwrite("along_normal", &Scene::alongNormal, "Also distances along A's normals.")
      .def_readonly("warnings", &Scene::warnings, "Warnings of the reader (e.g. bones a Motion file has no pose for).")
      .def_property_readonly(
          "bone_names",
          [](const Scene& s) {
            std::vector<std::string> n;
            for (const auto& b : s.bones) n.push_back(b.name());
            return n;
          },
          "Bone names, in scene order.")
      .def("bone_index", &Scene::boneIndex, py::arg("name"), "Index of a bone; InvalidInput listing the bones otherwise.")
      .def("position_index", &Scene::positionIndex, py::arg("name"), "Index of a position; InvalidInput otherwise.")
      .def("validate", &Scene::validate, "Checks sizes, pair indices, thresholds < max_distance, ...; raises InvalidInput.")
      .def("__repr__", [](const Scene& s) {
        return detail::concat("carpus.analysis.Scene(", s.bones.size(), " bones, ", s.positions.size(), " positions, ",
                              s.autoPairs ? std::string("auto pairs") : detail::concat(s.pairs.size(), " pairs"), ")");
      });

  m.def(
      "read_scene",
      [](const std::filesystem::path& path, int resolution) {
        SceneReadOptions o;
        if (resolution > 0) o.bone.resolution = resolution;
        const std::string p = pathString(path);
        py::gil_scoped_release release;
        return readScene(p, o);
      },
      py::arg("path"), py::arg("resolution") = 0,
      "read_scene(path, resolution=0) -> Scene: reads a scene description (JSON; bones as surfaces or meshes, "
      "positions with poses or Motion files, pairs or 'auto', thresholds_mm, ...; paths relative to the file). "
      "resolution > 0: default sampling of smooth bones (the file's 'resolution' overrides it). Errors name the "
      "file and the JSON path.");
  m.def(
      "parse_scene",
      [](const std::string& text, const std::string& source, const std::filesystem::path& baseDir, int resolution) {
        SceneReadOptions o;
        if (resolution > 0) o.bone.resolution = resolution;
        return parseScene(text, source, pathString(baseDir), o);
      },
      py::arg("text"), py::arg("source") = "<string>", py::arg("base_dir") = ".", py::arg("resolution") = 0,
      "parse_scene(text, source='<string>', base_dir='.', resolution=0) -> Scene: the same from a JSON string; "
      "relative paths are resolved against base_dir.");
  m.def(
      "find_pairs",
      [](const Scene& s, double distance, int threads) {
        py::gil_scoped_release release;
        return findPairs(s, distance, threads);
      },
      py::arg("scene"), py::arg("distance"), py::arg("threads") = 0,
      "find_pairs(scene, distance, threads=0) -> list of (a, b): bone pairs (a < b) closer than `distance` mm in "
      "some position.");

  py::class_<PySceneAnalysis>(
      m, "SceneAnalysis",
      "Result of analyze_scene: pairs (bone index pairs analysed), results (list of dicts, one per position and "
      "pair, position-major: position, position_index, pair (names), a, b, min_distance_mm (None when beyond the "
      "cut-off), closest_point_a/b, interpenetrating, refined, penetrating_samples, contacts (list of dicts "
      "threshold_mm, area_mm2, centroid, centroid_in_a, mean_distance_mm), threshold_for_target_mm, map "
      "(KeptMap or None; expand_map gives the DistanceMap)), seconds, samples.")
      .def_property_readonly("pairs", [](const PySceneAnalysis& A) { return A.analysis.pairs; },
                             "List of (a, b) bone indices analysed.")
      .def_property_readonly(
          "pair_names",
          [](const PySceneAnalysis& A) {
            py::list l;
            for (const auto& [a, b] : A.analysis.pairs)
              l.append(py::make_tuple(A.bones[static_cast<std::size_t>(a)], A.bones[static_cast<std::size_t>(b)]));
            return l;
          },
          "List of (name_a, name_b) analysed.")
      .def_property_readonly(
          "results",
          [](const PySceneAnalysis& A) {
            py::list l;
            for (const auto& r : A.analysis.results) l.append(pairResultDict(A, r));
            return l;
          },
          "List of result dicts (see the class help), results[p * len(pairs) + k].")
      .def(
          "at",
          [](const PySceneAnalysis& A, const py::object& position, const py::object& pair) {
            int p = -1, k = -1;
            if (py::isinstance<py::str>(position)) {
              const std::string name = position.cast<std::string>();
              for (std::size_t i = 0; i < A.positions.size(); ++i)
                if (A.positions[i] == name) p = static_cast<int>(i);
              if (p < 0) CARPUS_THROW_INPUT("unknown position '", name, "'");
            } else {
              p = position.cast<int>();
            }
            if (py::isinstance<py::int_>(pair)) {
              k = pair.cast<int>();
            } else {
              const auto names = pair.cast<std::pair<std::string, std::string>>();
              for (std::size_t i = 0; i < A.analysis.pairs.size(); ++i) {
                const auto& [a, b] = A.analysis.pairs[i];
                if (A.bones[static_cast<std::size_t>(a)] == names.first && A.bones[static_cast<std::size_t>(b)] == names.second)
                  k = static_cast<int>(i);
              }
              if (k < 0) CARPUS_THROW_INPUT("pair (", names.first, ", ", names.second, ") was not analysed");
            }
            if (p < 0 || p >= static_cast<int>(A.positions.size())) CARPUS_THROW_INPUT("position ", p, " out of range");
            if (k < 0 || k >= static_cast<int>(A.analysis.pairs.size())) CARPUS_THROW_INPUT("pair ", k, " out of range");
            return pairResultDict(A, A.analysis.at(p, k));
          },
          py::arg("position"), py::arg("pair"),
          "at(position, pair) -> dict: the result of a position (name or index) and pair (index or (name_a, name_b)).")
      .def_property_readonly("seconds", [](const PySceneAnalysis& A) { return A.analysis.seconds; },
                             "Wall time of the distance maps and contacts, s.")
      .def_property_readonly("pair_search_seconds", [](const PySceneAnalysis& A) { return A.analysis.pairSearchSeconds; },
                             "Wall time of finding the pairs (auto), s.")
      .def_property_readonly("samples", [](const PySceneAnalysis& A) { return A.analysis.samples; },
                             "Sample points queried.")
      .def("__len__", [](const PySceneAnalysis& A) { return A.analysis.results.size(); });

  m.def(
      "analyze_scene",
      [](const Scene& s, int threads, bool keepMaps) {
        AnalysisOptions o;
        o.threads = threads;
        o.keepMaps = keepMaps;
        PySceneAnalysis A;
        for (const auto& b : s.bones) A.bones.push_back(b.name());
        A.positions = s.positions;
        py::gil_scoped_release release;
        A.analysis = analyzeScene(s, o);
        return A;
      },
      py::arg("scene"), py::arg("threads") = 0, py::arg("keep_maps") = true,
      "analyze_scene(scene, threads=0, keep_maps=True) -> SceneAnalysis: for every position and pair, the "
      "distance map of the pair's first bone against the second, the closest pair, the contact regions per "
      "threshold (refined ContactField) and the threshold for the target area. Parallel, results independent of "
      "`threads`; releases the GIL. Raises InvalidInput for an invalid scene. Same numbers as `carpus analyze`.");
  m.def(
      "results_json",
      [](const Scene& s, const PySceneAnalysis& A) { return resultsJson(s, checkedAnalysis(s, A)); },
      py::arg("scene"), py::arg("analysis"),
      "results_json(scene, analysis) -> str: the results.json text of `carpus analyze` (json.loads it; infinite "
      "distances are null).");
  m.def(
      "results_csv", [](const Scene& s, const PySceneAnalysis& A) { return resultsCsv(s, checkedAnalysis(s, A)); },
      py::arg("scene"), py::arg("analysis"), "results_csv(scene, analysis) -> str: the results.csv text.");
  m.def(
      "expand_map",
      [](const Scene& s, const PySceneAnalysis& A, int index) { return expandMap(s, checkedResult(s, A, index)); },
      py::arg("scene"), py::arg("analysis"), py::arg("index"),
      "expand_map(scene, analysis, index) -> DistanceMap: the full distance map of results[index] (bone a's "
      "samples and normals in the position's pose, distances, nearest, closest points), rebuilt from the kept "
      "compact map, equal to distance_map's. Needs keep_maps.");
  m.def(
      "result_mesh",
      [](const Scene& s, const PySceneAnalysis& A, int index) {
        return resultMesh(s, checkedAnalysis(s, A), checkedResult(s, A, index));
      },
      py::arg("scene"), py::arg("analysis"), py::arg("index"),
      "result_mesh(scene, analysis, index) -> Mesh: bone a's triangles of results[index] in the position's pose "
      "with scalars distance_mm (capped), far, inside and normal_distance_mm (when computed). Needs keep_maps.");
  m.def(
      "write_report",
      [](const std::filesystem::path& dir, const Scene& s, const PySceneAnalysis& A, bool meshes, bool pictures) {
        const SceneAnalysis& R = checkedAnalysis(s, A);
        ReportOptions o;
        o.meshes = meshes;
        o.pictures = pictures;
        const std::string d = pathString(dir);
        py::gil_scoped_release release;
        return writeReport(d, s, R, o);
      },
      py::arg("dir"), py::arg("scene"), py::arg("analysis"), py::arg("meshes") = true, py::arg("pictures") = true,
      "write_report(dir, scene, analysis, meshes=True, pictures=True) -> list of files: results.json, "
      "results.csv and (options) maps/*.ply|.vtk and pictures/*.png into dir (created), each atomically.");
}

}  // namespace carpus::python
