// Pose series (bone -> position -> rigid pose) and their files: carpus JSON and CSV, and the wrist
// database Motion files (one file per wrist position, 15 bones). Layouts: docs/kinematics.md.
//
// Pose convention: the pose T of a bone in a position maps the bone in the reference scan to the same
// bone in that position, x_position = R x_reference + t (mm). The reference position's pose is the
// identity.
#pragma once

#include <array>
#include <iosfwd>
#include <map>
#include <string>
#include <vector>

#include "carpus/kinematics/rigid_transform.h"

namespace carpus::kinematics {

/// Poses of bones in wrist positions, with the bone and position names in insertion order.
class PoseSeries {
 public:
  explicit PoseSeries(std::string referencePosition = "reference");

  /// Name of the reference position (the scan the poses start from). pose(bone, reference) is the
  /// identity for every known bone unless a pose was stored for it explicitly.
  const std::string& referencePosition() const { return reference_; }
  void setReferencePosition(const std::string& name);

  const std::vector<std::string>& boneNames() const { return bones_; }
  /// Positions that were added (by addPosition or setPose), in insertion order; the reference is listed
  /// only if it was added.
  const std::vector<std::string>& positionNames() const { return positions_; }

  /// Add a name (no-op when present). Names must be non-empty; throws InvalidInput otherwise.
  void addBone(const std::string& bone);
  void addPosition(const std::string& position);

  /// Stores a pose (adds the bone and the position names if new; replaces an existing pose).
  void setPose(const std::string& bone, const std::string& position, const RigidTransform& pose);

  bool hasBone(const std::string& bone) const;
  /// True for an added position and for the reference.
  bool hasPosition(const std::string& position) const;
  /// True when pose(bone, position) would succeed (stored, or the reference for a known bone).
  bool hasPose(const std::string& bone, const std::string& position) const;
  /// True when a pose was stored for (bone, position) (the implicit reference identity is not stored).
  bool hasStoredPose(const std::string& bone, const std::string& position) const;

  /// The pose of `bone` in `position`. Throws InvalidInput:
  ///   "unknown bone 'xyz'; known bones: rad, uln, ..."
  ///   "unknown position 'p9'; known positions: neutral (reference), p1, ..."
  ///   "bone 'lun' has no pose in position 'p2'"
  const RigidTransform& pose(const std::string& bone, const std::string& position) const;

  /// Pose of `moving` relative to `fixed` in `position`: pose(fixed)^-1 * pose(moving) (rigid_transform.h
  /// relativePose): the motion of `moving` relative to `fixed` from the reference to `position`, in the
  /// reference scan's coordinates with `fixed` held in place.
  RigidTransform relativePose(const std::string& moving, const std::string& fixed,
                              const std::string& position) const;
  /// Motion of `moving` relative to `fixed` from position `from` to position `to` (fixed held in place).
  RigidTransform relativeMotion(const std::string& moving, const std::string& fixed, const std::string& from,
                                const std::string& to) const;

  /// Number of stored poses.
  int size() const;

 private:
  [[noreturn]] void throwUnknownBone(const std::string& bone) const;
  [[noreturn]] void throwUnknownPosition(const std::string& position) const;

  std::string reference_;
  std::vector<std::string> bones_;
  std::vector<std::string> positions_;
  std::map<std::string, std::map<std::string, RigidTransform>> poses_;
};

struct PoseReadOptions {
  /// Rigidity tolerance of every matrix read (RigidTransform::fromMatrix4).
  double rigidTolerance = kRigidTolerance;
  /// After a matrix passed the rigidity check, replace its rotation by the nearest rotation (SVD), so
  /// that it is orthonormal to rounding. Off by default: the values are kept as read.
  bool projectToRotation = false;
};

// ---- carpus JSON --------------------------------------------------------------------------------
// {"format": "carpus-poses", "version": 1, "units": "mm", "reference": "neutral",
//  "bones": ["rad", "lun"], "positions": ["p1", "p2"],
//  "poses": {"lun": {"p1": [[r00, r01, r02, t0], [r10, r11, r12, t1], [r20, r21, r22, t2], [0, 0, 0, 1]]}}}
// Reading: "poses" is required; "reference" defaults to "reference"; "bones"/"positions" (optional)
// fix the order and may list names without poses; every name in "poses" must then be listed;
// "format", if present, must be "carpus-poses"; "version", if present, must be 1; "units", if present,
// must be "mm". Errors name the file and the bone/position.

PoseSeries readPosesJson(const std::string& path, const PoseReadOptions& options = {});
/// Parses JSON text; `source` starts every error message (normally the file path).
PoseSeries parsePosesJson(const std::string& text, const std::string& source,
                          const PoseReadOptions& options = {});
std::string posesToJson(const PoseSeries& series);
/// Writes atomically (the file is replaced only when complete).
void writePosesJson(const std::string& path, const PoseSeries& series);

// ---- CSV ----------------------------------------------------------------------------------------
// Optional comment lines starting with '#'; "# reference: <name>" sets the reference position. Then the
// header "position,bone,m00,m01,m02,m03,m10,m11,m12,m13,m20,m21,m22,m23" (m_ij = row i, column j of the
// 4x4 matrix; the last row is implied), then one line per pose. Order of first appearance gives the
// position and bone order. Blank lines are ignored; CRLF accepted. Names may not contain ',', '"',
// '#' at the start, or line breaks (no quoting).

PoseSeries readPosesCsv(const std::string& path, const PoseReadOptions& options = {});
PoseSeries parsePosesCsv(std::istream& in, const std::string& source, const PoseReadOptions& options = {});
void writePosesCsv(std::ostream& out, const PoseSeries& series);
void writePosesCsv(const std::string& path, const PoseSeries& series);

// ---- Wrist database Motion files ------------------------------------------------------------------
// One file per wrist position: 15 blocks of 4 lines, bones in the order of motionFileBones(); in each
// block lines 1-3 are the rows of R (3 numbers each) and line 4 is T (3 numbers, mm), with
// x_position = R x_neutral + T. Numbers separated by spaces and/or tabs; LF or CRLF line ends; blank
// (whitespace-only) lines are allowed only after the 60 data lines. Anything else is an error naming the
// file, the line, the bone and the row, e.g. "Motion03.dat: line 14 (bone lun, row 2): expected 3
// numbers, found 2".

/// rad uln sca lun trq pis tpd tpm cap ham mc1 mc2 mc3 mc4 mc5.
const std::array<std::string, 15>& motionFileBones();

/// The 15 poses of a Motion file, in motionFileBones() order.
std::vector<RigidTransform> readMotionFile(const std::string& path, const PoseReadOptions& options = {});
std::vector<RigidTransform> parseMotionFile(std::istream& in, const std::string& source,
                                            const PoseReadOptions& options = {});
/// Reads a Motion file and stores its 15 poses in `series` under `position`.
void addMotionFile(PoseSeries& series, const std::string& path, const std::string& position,
                   const PoseReadOptions& options = {});
/// Writes the 15 poses of `position` (every bone of motionFileBones() must have a pose, else
/// InvalidInput; the reference position gives identities unless stored) in the shortest decimal form
/// that reads back exactly, tab-separated, LF line ends.
void writeMotionFile(std::ostream& out, const PoseSeries& series, const std::string& position);
void writeMotionFile(const std::string& path, const PoseSeries& series, const std::string& position);

}  // namespace carpus::kinematics
