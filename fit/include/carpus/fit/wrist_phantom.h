// A phantom wrist with known ground truth: 15 smooth phantom bones (phantom.h) in a plausible
// anatomical arrangement of a right wrist, and a phantom carpal motion over ~10 wrist positions.
// For `carpus demo`, kinematics tests and the analysis benchmark: every bone surface and every pose
// is known exactly, and no two bones interpenetrate in any position. Layout, motion law and the
// measured joint spaces: docs/phantom.md, "Phantom wrist".
//
// World frame (mm): origin at the centre of the capitate head (the centre of all rotations),
// z along the forearm (proximal -> distal), x radial, y dorsal. The radius and ulna are fixed; the
// distal row and the metacarpals move rigidly with the hand; the proximal row follows with a fraction
// of the hand's rotation.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "carpus/fit/phantom.h"

namespace carpus::fit {

/// One bone of the phantom wrist.
struct WristBone {
  std::string name;            ///< "radius", "ulna", "scaphoid", ..., "mc1".."mc5"
  PhantomShape shape;          ///< the bone in its shape frame
  /// Shape frame -> world at the neutral (reference) position.
  Eigen::Isometry3d placement = Eigen::Isometry3d::Identity();
};

/// One wrist position: the hand angles and the rigid motion of every bone.
struct WristPosition {
  std::string name;            ///< "neutral", "flex20", "ext40", "rd10", "ud20", "dart", ...
  double flexionDeg = 0;       ///< hand flexion (+, palmar) / extension (-), degrees
  double radialDeviationDeg = 0;  ///< radial (+) / ulnar (-) deviation, degrees
  /// Per bone: world neutral -> world in this position; the bone in this position is
  /// motion[b] * placement (shape frame -> world).
  std::vector<Eigen::Isometry3d> motion;
};

struct WristPhantomOptions {
  /// Number of positions, 1..10, taken in this order from: neutral, flex20, flex40, ext20, ext40,
  /// rd10, rd20, ud10, ud25, dart (extension 30 + radial deviation 15).
  int positions = 10;
  /// 0: nominal shapes. Otherwise bone b gets ShapeVariation{seed = splitmix64(seed + b),
  /// amount = variationAmount} on top of its nominal scale and proportions (another "person").
  std::uint64_t seed = 0;
  double variationAmount = 0.04;  ///< relative spread of the per-bone variation, [0, 0.1]
  /// Extra per-bone variation by bone name (wristBoneNames(), e.g. "lunate"): its scale and
  /// proportions multiply the bone's nominal ones (and must keep them valid, see ShapeVariation);
  /// a nonzero seed replaces the draw from `seed` for that bone (with its amount). Used by phantom
  /// cohorts (cohort.h) to give subjects known shape modes. Empty (default): no change. An unknown
  /// or repeated name throws InvalidInput.
  std::vector<std::pair<std::string, ShapeVariation>> boneVariations;
};

struct WristPhantom {
  std::vector<WristBone> bones;          ///< 15 bones, order of wristBoneNames()
  std::vector<WristPosition> positions;  ///< positions[0] is "neutral" (identity motions)
  /// Articulating pairs (bone indices, first < second): joint spaces of ~1-3 mm at neutral and
  /// >= 0.3 mm in every position.
  std::vector<std::pair<int, int>> articulations;

  int nBones() const { return static_cast<int>(bones.size()); }
  int nPositions() const { return static_cast<int>(positions.size()); }
  /// Index of the bone `name`; throws InvalidInput "unknown wrist bone 'x'; bones: radius, ..." otherwise.
  int boneIndex(const std::string& name) const;
  /// Index of the position `name`; throws InvalidInput listing the positions otherwise.
  int positionIndex(const std::string& name) const;
  /// Shape frame -> world of bone b in position p: positions[p].motion[b] * bones[b].placement.
  Eigen::Isometry3d pose(int bone, int position) const;
};

/// The bone names in order: radius, ulna, scaphoid, lunate, triquetrum, pisiform, trapezium,
/// trapezoid, capitate, hamate, mc1, mc2, mc3, mc4, mc5.
const std::vector<std::string>& wristBoneNames();

/// Builds the phantom wrist (a few ms: placements are tuned constants). Throws InvalidInput for
/// options out of range (the message names the field).
WristPhantom makeWristPhantom(const WristPhantomOptions& options = {});

/// The position with hand angles (flexionDeg, radialDeviationDeg) under the phantom's motion law
/// (smooth in the angles; both in [-60, 60]): the hand (distal row, metacarpals) rotates by the
/// rotation vector (flexion, radial deviation, 0) about the capitate head centre; the scaphoid by
/// (0.7 flexion + 0.25 rd, 0.6 rd, 0), the lunate, triquetrum and pisiform by
/// (0.5 flexion + 0.2 rd, 0.5 rd, 0); radius and ulna stay.
WristPosition makeWristPosition(const WristPhantom& phantom, const std::string& name, double flexionDeg,
                                double radialDeviationDeg);

/// CT-style sampling of bone b in position p with the scanner's slice planes fixed in the world:
/// options.sliceNormal (default world z, the forearm axis) and options.sliceOffset are world-frame
/// (an unset offset is drawn from options.seed, so every bone of a scan shares the planes);
/// missing regions stay in the bone's shape frame; options.rotation / translation must be the
/// identity (throws InvalidInput otherwise). Output in world coordinates. The returned
/// `options` are those passed to sampleCt in the shape frame (slice normal and offset mapped, the
/// bone's pose as rotation and translation): sampleCt(shape, result.options) reproduces it.
CtSampling sampleWristBone(const WristPhantom& phantom, int bone, int position, CtOptions options = {});

/// Truth mesh (truthMesh(shape, spacing)) of bone b in position p, world coordinates.
PolygonMesh wristTruthMesh(const WristPhantom& phantom, int bone, int position, double spacing = 0.5);

/// Joint spaces: gaps(i, p) = minimum signed distance (mm, < 0 when they interpenetrate) between
/// the truth surfaces of pairs[i] in position p, from truth-mesh vertices at `spacing` mm of either
/// bone (signed distance by projectToTruth in the other bone's shape frame), refined by alternating
/// closest-point projections; accurate to ~1e-6 mm for separated convex-ish contacts.
Eigen::MatrixXd measureWristGaps(const WristPhantom& phantom, const std::vector<std::pair<int, int>>& pairs,
                                 double spacing = 1.0);

}  // namespace carpus::fit
