// Phantom bones with known ground truth, for tests, benchmarks and the demo: carpal-sized smooth
// implicit surfaces (the eight carpals, a torus, and cut radius, ulna and metacarpal-base ends; a
// whole phantom wrist built from them is in wrist_phantom.h), their exact closest
// point, a fine truth mesh, a CT-style contour sampler (slices 1 mm apart, dense along contours,
// noise, missing caps, spurious inner points, rigid motion), named landmarks, and a matching coarse
// generator polyhedron per shape. Formulas and reproduction recipe: docs/phantom.md.
//
// Conventions: millimetres; the shape frame has z proximal -> distal, x radial, y dorsal (loosely,
// these are phantoms); F(x) < 0 inside, |grad F| ~ 1 on the surface, outward normal = grad F / |grad F|.
// The open shapes ("radius", "ulna", "metacarpal") are the part z > cutHeight() of the zero set; their
// domain is F < 0, z > cut. The metacarpal's frame is turned 180 degrees about y (z from the shaft to
// the base, x ulnar), so that its cut is at low z too.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "carpus/surface/error.h"
#include "carpus/surface/mesh.h"

namespace carpus::fit {

/// The names makeShape() accepts: "scaphoid", "lunate", "capitate", "torus", "radius", then (added for
/// the phantom wrist) "triquetrum", "pisiform", "trapezium", "trapezoid", "hamate", "ulna",
/// "metacarpal".
const std::vector<std::string>& phantomShapeNames();

/// How one instance of a shape type differs from the nominal one.
struct ShapeVariation {
  double scale = 1.0;                                      ///< overall size factor, > 0 (1 = nominal)
  Eigen::Vector3d proportions = Eigen::Vector3d::Ones();   ///< extra stretch of x, y, z, each in [0.5, 2]
  /// 0: exactly the nominal parameters (times scale and proportions). Otherwise a reproducible random
  /// instance: every axis stretch is multiplied by 1 + amount*u and every shape parameter by
  /// 1 + amount/2*u, u uniform in [-1, 1] drawn from mt19937_64(seed).
  std::uint64_t seed = 0;
  double amount = 0.1;                                     ///< relative spread of the random draw, [0, 0.3]
};

/// A named anatomical-like point on the truth surface (shape frame unless said otherwise).
struct PhantomLandmark {
  std::string name;
  Eigen::Vector3d position;
};

/// Closest point on the truth surface.
struct TruthProjection {
  Eigen::Vector3d point = Eigen::Vector3d::Zero();   ///< foot point, |F| < 1e-10 (in fact ~1e-14)
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ(); ///< outward unit normal at the foot point
  double signedDistance = 0;  ///< |x - point|, negative when F(x) < 0; exactly 0 on the surface
  bool onBoundary = false;    ///< open shape only: the foot lies on the cut boundary curve
  int iterations = 0;         ///< Newton iterations of the closest-point solve
  Status status = Status::Success;  ///< NoConvergence if the tolerance (1e-10 mm) was not reached
};

/// One phantom bone: a smooth (C^inf) implicit function built from smoothly blended ellipsoid-like
/// primitives, mapped by the variation. Immutable and cheap to copy (shared state).
class PhantomShape {
 public:
  // --- identity
  const std::string& name() const;
  const ShapeVariation& variation() const;
  /// Shape parameters after the random draw (before scale and proportions), name -> value (mm, deg).
  const std::vector<std::pair<std::string, double>>& parameters() const;
  /// The diagonal of the linear map from the parameter frame to the shape frame:
  /// scale * proportions (* the random axis stretch).
  const Eigen::Vector3d& axisScales() const;

  // --- topology and extent
  bool isOpen() const;          ///< true for "radius", "ulna" and "metacarpal"
  double cutHeight() const;     ///< z of the cut plane (open shape); -infinity for closed shapes
  int genus() const;            ///< of the truth surface (1 for the torus, else 0)
  int nBoundaryLoops() const;   ///< 1 for an open shape, else 0
  /// Box containing the truth surface with a margin (its z-minimum is cutHeight() for the open shape).
  const Eigen::AlignedBox3d& boundingBox() const;

  // --- implicit function
  double value(const Eigen::Vector3d& x) const;
  Eigen::Vector3d gradient(const Eigen::Vector3d& x) const;
  double valueAndGradient(const Eigen::Vector3d& x, Eigen::Vector3d& gradient) const;
  /// F(x) < 0 and, for the open shape, z > cutHeight().
  bool isInside(const Eigen::Vector3d& x) const;

  // --- projections
  /// Closest point on the truth surface, in double: Newton on the zero set (Hessian of the
  /// Lagrangian, line search on the distance, every iterate re-projected onto F = 0) from the
  /// gradient foot and from every surface seed (a 0.8 mm truth mesh, built on first use) that could
  /// be closer and lies in another basin, so the result is the global closest point also for points
  /// deep inside or far away. Converged when the tangential residual is < 1e-12 mm (then |F| ~ 1e-14).
  /// For the open shape the surface is z >= cutHeight(); the foot may lie on the boundary curve.
  /// Thread-safe.
  TruthProjection projectToTruth(const Eigen::Vector3d& x) const;
  Eigen::Vector3d closestPointOnTruth(const Eigen::Vector3d& x) const;
  /// projectToTruth(x).signedDistance (sign of F(x)): accurate to ~1e-12 mm.
  double signedDistanceToTruth(const Eigen::Vector3d& x) const;
  /// Newton steps x <- x - F grad F / |grad F|^2 (damped) until |F| ~ 1e-14: a point of F = 0 near x,
  /// not the closest one. Throws InternalError if it cannot converge.
  Eigen::Vector3d projectAlongGradient(const Eigen::Vector3d& x) const;
  /// Same, restricted to the plane through x with normal `planeNormal` (unit): the in-plane
  /// gradient is used, so the result stays in the plane. Used for CT contours.
  Eigen::Vector3d projectInPlane(const Eigen::Vector3d& x, const Eigen::Vector3d& planeNormal) const;
  /// First point of F = 0 on the ray origin + s * direction (s > 0) from an inside origin (F < 0);
  /// std::nullopt when the origin is not inside or the ray does not leave the bounding box.
  std::optional<Eigen::Vector3d> firstHit(const Eigen::Vector3d& origin,
                                          const Eigen::Vector3d& direction) const;
  /// max of axis . y over the truth surface (axis unit), to 1e-9 mm.
  double support(const Eigen::Vector3d& axis) const;

  // --- landmarks
  const std::vector<PhantomLandmark>& landmarks() const;
  /// Throws InvalidInput "<shape>: unknown landmark '<name>'; landmarks: ..." for other names.
  const Eigen::Vector3d& landmark(const std::string& name) const;

  struct Impl;

 private:
  explicit PhantomShape(std::shared_ptr<const Impl> impl) : impl_(std::move(impl)) {}
  friend PhantomShape makeShape(const std::string& name, const ShapeVariation& variation);
  friend PolygonMesh phantomGenerator(const PhantomShape& shape);
  std::shared_ptr<const Impl> impl_;
};

/// Builds the phantom `name` (see phantomShapeNames()). Throws InvalidInput for an unknown name
/// ("unknown phantom shape 'x'; known shapes: scaphoid, lunate, ..., metacarpal") or an
/// invalid variation (the message names the field, its value and the allowed range).
PhantomShape makeShape(const std::string& name, const ShapeVariation& variation = {});

/// Fine triangle mesh of the truth surface: marching tetrahedra (6 Kuhn tetrahedra per cube) on a
/// grid of `spacing` mm (e.g. 0.25), every vertex the exact root of F on its grid edge (|F| ~ 1e-14),
/// outward triangles, unit vertex normals. A closed 2-manifold with the shape's genus; the open shape
/// is cut exactly at z = cutHeight() with one boundary loop there. Grid vertices with |F| < 0.02
/// spacing are nudged off the surface first, so no triangle is degenerate. spacing in [0.05, 5].
PolygonMesh truthMesh(const PhantomShape& shape, double spacing = 0.25);

/// Coarse generator polyhedron of the shape type, all quads (36-48; the torus 32):
/// rings of 8 vertices on the surface swept along the bone's axis, capped by 4 quads around a tip
/// vertex; the torus a ring of 8 boxes; the radius a tube closed at its distal end, its proximal
/// ring on the cut boundary. Genus 0 closed / genus 1 / one boundary loop; outward faces; every
/// vertex on the truth surface. Valid for carpus::Polyhedron::fromMesh.
PolygonMesh phantomGenerator(const PhantomShape& shape);

// ------------------------------------------------------------------------------------------------
// CT-style sampling

/// Removes the points with normal . x > offset (shape frame; normal need not be unit).
struct MissingHalfSpace {
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
  double offset = 0;
};
/// Removes the points with |x - center| < radius (shape frame).
struct MissingSphere {
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  double radius = 0;
};
/// The "depth mm-deep missing cap" along `axis`: the half-space axis . x > support(axis) - depth.
MissingHalfSpace missingCap(const PhantomShape& shape, const Eigen::Vector3d& axis, double depth);

struct CtOptions {
  double sliceSpacing = 1.0;                               ///< mm between slice planes, > 0
  Eigen::Vector3d sliceNormal = Eigen::Vector3d::UnitZ();  ///< slice plane normal (shape frame)
  /// Planes are sliceNormal . x = sliceOffset + k * sliceSpacing (sliceNormal normalised), mm.
  /// Unset: drawn uniformly in [0, sliceSpacing) from `seed`.
  std::optional<double> sliceOffset;
  double contourSpacing = 0.1;  ///< mm of arc length between consecutive points of a contour, > 0
  double contourGrid = 0.1;     ///< mm, cell of the marching-squares grid that finds the contours
  double noiseSigma = 0.0;      ///< mm, std of the in-plane Gaussian noise per in-plane axis, >= 0
  std::uint64_t seed = 1;       ///< all random draws (offset, contour start, noise, spurious points)
  std::vector<MissingHalfSpace> missingHalfSpaces;  ///< regions with no data (all points dropped)
  std::vector<MissingSphere> missingSpheres;
  /// Spurious points inside the bone: exactly round(spuriousFraction * #surface points kept) of them,
  /// uniform over the slice cross-sections (or the volume), at least spuriousMinDepth mm deep, never
  /// in a missing region. In [0, 1).
  double spuriousFraction = 0.0;
  double spuriousMinDepth = 0.5;  ///< mm below the surface, >= 0
  bool spuriousOnSlices = true;   ///< true: on the slice planes (as in CT data); false: in the volume
  /// Rigid motion applied last to every output point: y = rotation * x + translation.
  /// rotation must be orthonormal with det +1 (to 1e-9).
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
};

struct CtSampling {
  /// Output points (#P x 3, output frame): the nSurfacePoints contour points (noisy), contour after
  /// contour in slice order and along each contour, then the nSpuriousPoints spurious points.
  Eigen::MatrixX3d points;
  Eigen::MatrixX3d cleanPoints;   ///< the same points before noise (on the truth surface to 1e-12)
  Eigen::VectorXi sliceIndex;     ///< slice of each point (index into slicePositions); -1: off-slice
  Eigen::VectorXi contourIndex;   ///< contour of each surface point (0..nContours-1); -1: spurious
  int nSurfacePoints = 0;
  int nSpuriousPoints = 0;
  bool isSpurious(int i) const { return i >= nSurfacePoints; }

  Eigen::Vector3d sliceNormal = Eigen::Vector3d::UnitZ();  ///< unit, output frame
  /// Slice k is the plane sliceNormal . y = slicePositions[k] (output frame), every plane that cuts
  /// the truth surface (also those whose points a missing region removed), 1 sliceSpacing apart.
  std::vector<double> slicePositions;
  std::vector<int> contoursPerSlice;  ///< contours found in each slice (before any removal)
  int nContours = 0;
  double noiseFloor = 0;  ///< mean |signedDistanceToTruth| of the noisy surface points, mm
  std::vector<PhantomLandmark> landmarks;  ///< the shape's landmarks in the output frame
  CtOptions options;      ///< the options used, sliceOffset resolved
};

/// Samples the shape like a segmented CT scan: in every slice plane, all contours of F = 0
/// (marching squares on a contourGrid grid, each point Newton-projected onto the contour in the
/// plane, resampled by arc length at contourSpacing and projected again; contours shorter than 3
/// spacings are dropped), then noise, missing regions, spurious points, rigid motion. The open shape
/// keeps the points with z > cutHeight(). Deterministic for given options. Throws InvalidInput for
/// bad options (field, value and expectation in the message).
CtSampling sampleCt(const PhantomShape& shape, const CtOptions& options = {});

struct PhantomWriteOptions {
  double truthSpacing = 0.25;   ///< mm, grid of truthMesh() for truth.ply
  bool writeClean = true;       ///< also clean.xyz
};

/// Writes, into folder `dir` (created if needed), everything in the output frame of `sampling`:
/// points.xyz, clean.xyz, truth.ply (binary, with normals), generator.obj, landmarks.csv
/// ("name,x,y,z") and summary.json (shape, variation, parameters, CT options, counts, noise floor,
/// slices, transform, files). Each file is written atomically. Throws InvalidInput on I/O errors.
void writePhantom(const std::string& dir, const PhantomShape& shape, const CtSampling& sampling,
                  const PhantomWriteOptions& options = {});

}  // namespace carpus::fit
