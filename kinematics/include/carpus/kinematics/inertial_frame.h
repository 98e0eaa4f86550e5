// Inertial properties of the solid bounded by a closed triangle/polygon mesh (unit density), its
// principal frame with deterministic axis signs, and frames from anatomical landmarks.
#pragma once

#include <Eigen/Core>
#include <string>

#include "carpus/kinematics/rigid_transform.h"
#include "carpus/surface/mesh.h"

namespace carpus::kinematics {

/// Mass properties of a solid of unit density (mass = volume, mm^3; moments in mm^5).
///
/// Principal axes (columns of `axes`, also the rotation of `frame`):
///  - sorted by increasing principal moment: e1 has the smallest moment (the long axis of an elongated
///    bone), e3 the largest;
///  - sign of e1 and e2: the third central moment of the volume along the axis, integral of
///    ((x - c) . e)^3 dV, is positive (the axis points toward the side with the longer tail / farther
///    extent). When that moment is negligible (|m3| <= 1e-6 * V * (moment / V)^(3/2), symmetric shapes)
///    the fallback is: the component of largest magnitude of the axis is positive (first on ties);
///  - e3 = e1 x e2 (right-handed; its sign is not chosen independently).
/// The axes of a (nearly) repeated moment are not determined by the shape: check relativeMomentGap.
struct InertialProperties {
  double volume = 0.0;                                ///< mm^3, > 0
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();  ///< mm
  Eigen::Matrix3d inertia = Eigen::Matrix3d::Zero();   ///< inertia tensor about the centroid, mm^5
  Eigen::Vector3d principalMoments = Eigen::Vector3d::Zero();  ///< increasing, mm^5
  Eigen::Matrix3d axes = Eigen::Matrix3d::Identity();          ///< columns e1 e2 e3, right-handed
  Eigen::Vector3d thirdMoments = Eigen::Vector3d::Zero();  ///< integral ((x - c) . e_i)^3 dV, mm^6
  /// min over i of (moment_{i+1} - moment_i) / moment_3: near 0 the corresponding axes are ill-defined.
  double relativeMomentGap = 0.0;
  /// Frame: rotation = axes, translation = centroid (maps frame coordinates to mesh coordinates).
  RigidTransform frame;
};

/// Volume, centroid, inertia tensor and principal frame of the solid bounded by `mesh` (divergence
/// theorem on a fan triangulation of each face, exact for polyhedra). The mesh must be closed
/// (every edge shared by exactly two faces, traversed in opposite directions) and oriented outward
/// (faces counter-clockwise seen from outside, positive volume). Throws InvalidInput, the message starting
/// with `context` (e.g. the file name) and naming the problem: fewer than 4 vertices, a face with fewer
/// than 3 vertices or an index out of range, a non-finite vertex, boundary edges (open mesh), an edge used
/// by more than two faces or twice in the same direction (non-manifold or inconsistent orientation),
/// negative volume (inverted orientation) or zero volume.
InertialProperties inertialProperties(const PolygonMesh& mesh, const std::string& context = "");

/// Orthonormal right-handed frame from landmarks: origin `origin`; the axis `primaryAxis` (0 = x, 1 = y,
/// 2 = z) points from origin to `primaryPoint`; the axis `secondaryAxis` is the component of
/// (secondaryPoint - origin) perpendicular to it; the third axis completes a right-handed frame.
/// Returns the frame as a RigidTransform (rotation columns = x y z axes, translation = origin).
/// Throws InvalidInput (naming `context`) for non-finite landmarks, equal axes indices, a primary point
/// at the origin, or collinear landmarks (angle between the two directions below 1e-6 rad).
RigidTransform frameFromLandmarks(const Eigen::Vector3d& origin, const Eigen::Vector3d& primaryPoint,
                                  const Eigen::Vector3d& secondaryPoint, int primaryAxis = 0,
                                  int secondaryAxis = 1, const std::string& context = "");

}  // namespace carpus::kinematics
