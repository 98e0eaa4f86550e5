// The bundled generators (data/generators/): the bone-type files are the phantom generators of the
// nominal shapes, one generator fits every instance of its bone type with corresponding parameters
// landing on corresponding anatomy, and the generic genus-0 capsule fits the real bones.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>

#include "carpus/fit/fit.h"
#include "carpus/fit/phantom.h"
#include "carpus/surface/closest_point.h"
#include "carpus/surface/mesh_io.h"

using namespace carpus;
using namespace carpus::fit;

namespace {

const std::string kGenerators = std::string(CARPUS_SOURCE_DIR) + "/data/generators/";

Eigen::Matrix3d rotationAbout(const Eigen::Vector3d& axis, double degrees) {
  return Eigen::AngleAxisd(degrees * 3.14159265358979323846 / 180.0, axis.normalized()).toRotationMatrix();
}

}  // namespace

// The shipped bone-type generators are exactly phantomGenerator() of the nominal shapes (made once by
// scripts/make_generators.py through `carpus phantom`); a drift between the two would silently change
// every fit that names the file.
TEST(BundledGenerators, BoneTypeFilesAreThePhantomGeneratorsOfTheNominalShapes) {
  for (const char* name : {"scaphoid", "lunate", "capitate", "radius"}) {
    const PolygonMesh expected = phantomGenerator(makeShape(name));
    const Polyhedron file = readPolyhedron(kGenerators + name + ".obj");
    const PolygonMesh got = file.toMesh();
    ASSERT_EQ(got.faces.size(), expected.faces.size()) << name;
    ASSERT_EQ(got.vertices.rows(), expected.vertices.rows()) << name;
    EXPECT_LT((got.vertices - expected.vertices).cwiseAbs().maxCoeff(), 1e-9) << name;
    for (std::size_t f = 0; f < got.faces.size(); ++f) EXPECT_EQ(got.faces[f], expected.faces[f]) << name << " face " << f;
    EXPECT_EQ(file.topology.nBoundaryLoops(), std::string(name) == "radius" ? 1 : 0) << name;
  }
  const Polyhedron capsule = readPolyhedron(kGenerators + "capsule.obj");
  EXPECT_EQ(capsule.topology.genus(), 0);
  EXPECT_EQ(capsule.topology.nBoundaryLoops(), 0);
}

// One generator, many people: instances of one bone type at other sizes and proportions (random shape
// parameters too), scanned in other orientations, are fitted with the nominal shape's generator. A
// landmark's parameters (quad, s, t) on the nominal fit, evaluated on another instance's fit, must land
// on that instance's own landmark: for the nominal shape turned by 35 degrees, within 0.05 mm of the
// reference fit's point moved alike (the fit is equivariant); and for the varied instances nearer to it than 0.4 x the distance between the two
// closest landmarks (no landmark is mistaken for another). Measured on the varied instances: at most
// 2.2 mm (scaphoid, 6.7 mm between its closest landmarks), 0.37 mm (lunate, 7.0) and 0.77 mm (capitate,
// 10.6) on bones 14-30 mm long. Without the 24-start alignment and its tie rule the scaphoid's axes
// were swapped (errors up to 9 mm) and the lunate turned by 180 degrees (up to 16 mm).
TEST(BundledGenerators, OneGeneratorFitsEveryInstanceWithCorrespondingParameters) {
  struct Instance {
    ShapeVariation variation;
    Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
    Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  };
  Instance turned, smaller, larger, varied;
  turned.rotation = rotationAbout(Eigen::Vector3d(1, 2, 3), 35);
  turned.translation = Eigen::Vector3d(40, -12, 7);
  varied.variation.scale = 0.85;
  varied.variation.proportions = Eigen::Vector3d(1.1, 0.95, 1.0);
  varied.variation.seed = 7;
  smaller = varied;
  smaller.rotation = turned.rotation;
  smaller.translation = turned.translation;
  larger.variation.scale = 1.2;
  larger.variation.proportions = Eigen::Vector3d(0.92, 1.05, 1.1);
  larger.variation.seed = 11;
  larger.rotation = rotationAbout(Eigen::Vector3d(-2, 1, 0.5), 60);
  larger.translation = Eigen::Vector3d(-5, 30, 60);
  for (const char* name : {"scaphoid", "lunate", "capitate"}) {
    const Polyhedron g = readPolyhedron(kGenerators + name + ".obj");
    CtOptions ct;
    ct.noiseSigma = 0.02;
    ct.seed = 5;
    const CtSampling ref = sampleCt(makeShape(name), ct);
    const FitResult refFit = fitSurface(ref.points, g);
    ASSERT_NE(refFit.status, Status::NumericalIssue) << name;
    const SurfaceQuery refQuery(refFit.surface);
    double spread = std::numeric_limits<double>::infinity();
    for (std::size_t i = 0; i < ref.landmarks.size(); ++i)
      for (std::size_t j = i + 1; j < ref.landmarks.size(); ++j)
        spread = std::min(spread, (ref.landmarks[i].position - ref.landmarks[j].position).norm());
    double worstTurned = 0, worstVaried = 0;
    for (const Instance* in : {&turned, &varied, &smaller, &larger}) {
      CtOptions o = ct;
      o.rotation = in->rotation;
      o.translation = in->translation;
      const CtSampling data = sampleCt(makeShape(name, in->variation), o);
      const FitResult fit = fitSurface(data.points, g);
      ASSERT_NE(fit.status, Status::NumericalIssue) << name;
      EXPECT_LT(fit.final.meanMm, 1.3 * data.noiseFloor) << name;
      ASSERT_EQ(data.landmarks.size(), ref.landmarks.size());
      for (std::size_t k = 0; k < ref.landmarks.size(); ++k) {
        const SurfacePoint foot = refQuery.closestPoint(ref.landmarks[k].position).foot;
        // The turned nominal shape is compared with the reference fit moved by the same motion (the
        // fit's own distance to the truth, up to 0.2 mm in the lunate's fossa, is not the question).
        const Eigen::Vector3d expected = in == &turned
                                             ? Eigen::Vector3d(in->rotation * refFit.surface.position(foot) + in->translation)
                                             : data.landmarks[k].position;
        const double err = (fit.surface.position(foot) - expected).norm();
        (in == &turned ? worstTurned : worstVaried) = std::max(in == &turned ? worstTurned : worstVaried, err);
        EXPECT_LT(err, in == &turned ? 0.05 : 0.4 * spread)
            << name << " " << data.landmarks[k].name << " (scale " << in->variation.scale << ")";
      }
    }
    std::printf("%s: corresponding landmarks at most %.3f mm apart when turned, %.3f mm on varied instances "
                "(closest landmark pair %.1f mm)\n",
                name, worstTurned, worstVaried, spread);
  }
}

// The generic genus-0 generator (data/generators/capsule.obj) on every real carpal bone of
// ../shared/data, with the dense-scan preset: the issue's goals, mean <= 0.03 and max <= 0.2 mm.
TEST(BundledGenerators, GenericCapsuleFitsTheRealCarpalBones) {
  const std::string dir = std::string(CARPUS_SHARED_DATA_DIR) + "/manske-carpal/";
  if (!std::filesystem::exists(dir)) GTEST_SKIP() << "real bone data not found at " << dir << " (../shared/data absent)";
  const Polyhedron g = readPolyhedron(kGenerators + "capsule.obj");
  for (const char* who : {"ControlSample1_R", "ControlSample2_L", "InjurySample1_R"})
    for (const char* type : {"Scaphoid", "Lunate", "Capitate"}) {
      const std::string file = dir + who + "_" + type + "_Mesh.vtk";
      const FitResult r = fitSurface(readMesh(file).vertices, g, denseScanOptions());
      std::printf("%s %s with the capsule: mean %.4f max %.4f mm, %.2f s\n", who, type, r.final.meanMm, r.final.maxMm,
                  r.seconds);
      EXPECT_NE(r.status, Status::NumericalIssue) << file << ": " << r.message;
      EXPECT_LE(r.final.meanMm, 0.03) << file;
      EXPECT_LE(r.final.maxMm, 0.2) << file;
    }
}
