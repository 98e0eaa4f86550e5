// Shape statistics of one bone type across subjects. Bones fitted with the same generator share one
// surface topology (same generator, same refinement, same charts), so equal (quad, s, t) are
// corresponding points and control points correspond one to one: the statistics need no
// correspondence search. Generalised Procrustes alignment (rigid, optionally with scale) of
// correspondence samples, then principal component analysis of the aligned shapes with the surface
// metric (area-weighted samples), modes expressed as control-point displacements so that every mode
// shape is again a smooth manifold surface. docs/shape_statistics.md.
//
// Correspondence is only as good as the fits: subjects must be fitted from a consistently placed
// generator (a start on another principal-axes sign choice gives a parameterisation turned by 180
// degrees, which shows up as a large residualRms of that subject).
// Conventions: mm; the mean frame is the first subject's own frame (the mean is put rigidly onto
// the first subject); mode indices are 0-based here and 1-based in the report files.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "carpus/analysis/joint_space.h"
#include "carpus/kinematics/rigid_transform.h"
#include "carpus/surface/manifold_surface.h"
#include "carpus/surface/mesh.h"

namespace carpus::analysis {

struct ShapeStatisticsOptions {
  int resolution = 6;          ///< correspondence samples: a resolution x resolution grid of cell centres per quad, [1, 64]
                               ///< (distanceToMean: cells per quad side of the sample tessellation)
  bool scaling = false;        ///< similarity Procrustes (size removed, geometric mean of the scales 1); default rigid (size kept)
  int maxModes = 0;            ///< modes kept; 0 = all (at most subjects - 1)
  double tolerance = 1e-10;    ///< Procrustes convergence: RMS change of the mean samples, mm
  int maxIterations = 100;     ///< Procrustes iterations; NoConvergence is an error, not a silent result
  int threads = 0;             ///< 0 = all cores; results do not depend on it
};

/// The statistical shape model of one bone type.
struct ShapeModel {
  std::vector<std::string> subjects;                 ///< in input order
  ManifoldSurface mean;                              ///< mean shape, in the mean frame (same topology)
  /// alignment[i] maps subject i's surface (its own frame) onto the mean frame; with scaling the
  /// subject is first scaled by scale[i] about the origin of its frame.
  std::vector<kinematics::RigidTransform> alignment;
  std::vector<double> scale;                         ///< 1 without scaling
  std::vector<SurfacePoint> sites;                   ///< the correspondence sites (quad, s, t): quad-major, then s, then t
  Eigen::VectorXd siteWeights;                       ///< area weight of each site on the mean (sum = mean area, mm^2)
  /// Per mode (largest first): variance (mm^2, area-weighted mean of squared displacement), its
  /// share of the total variance, and the cumulative share.
  Eigen::VectorXd variance, explained, cumulative;
  /// Total variance of the cohort (mm^2): sum over all n - 1 modes, also those not kept, so that
  /// explained[j] = variance[j] / totalVariance.
  double totalVariance = 0;
  /// modes[j]: control-point displacement of mode j for one standard deviation (+1 SD), so that
  /// mean + c * modes[j] is the shape c SD along mode j. Unit RMS (area-weighted) displacement
  /// times sqrt(variance[j]).
  std::vector<ControlPoints> modes;
  Eigen::MatrixXd scores;                            ///< subjects x modes, in SD units (each column: mean 0, sample SD 1)
  Eigen::VectorXd residualRms;                       ///< per subject: RMS (mm) of aligned subject - mean at the sites
  int iterations = 0;                                ///< Procrustes iterations used
};

/// Builds the model of `surfaces` (one per subject, at least 3). Throws InvalidInput naming the
/// subject when its surface has another topology or patch layout than the first one (different
/// generator or options), when names are not distinct, or when fewer than 3 subjects are given;
/// throws InvalidInput ("shape model: Procrustes alignment did not converge ...") when the alignment
/// does not converge.
ShapeModel buildShapeModel(const std::vector<std::string>& subjects,
                           const std::vector<const ManifoldSurface*>& surfaces,
                           const ShapeStatisticsOptions& options = {});

/// The shape `sd` standard deviations along mode `mode` (mean frame): control points mean + sd *
/// modes[mode]; generator and manifold vertices stay the mean's (the control points define the
/// surface). Throws InvalidInput for a mode index out of range or a non-finite sd.
ManifoldSurface modeShape(const ShapeModel& model, int mode, double sd);

/// The surface of subject i moved (and scaled) onto the mean frame: all three geometry arrays
/// transformed (the control-point weights sum to one, so this is the moved surface exactly).
/// Throws InvalidInput for an index out of range or a surface of another topology.
ManifoldSurface alignedSubject(const ShapeModel& model, const ManifoldSurface& subject, int i);

/// Where the surface point `site` lies on each subject: rows = subjects, in the mean frame when
/// `aligned`, else in each subject's own frame.
Eigen::MatrixX3d pointAcrossSubjects(const ShapeModel& model,
                                     const std::vector<const ManifoldSurface*>& surfaces,
                                     const SurfacePoint& site, bool aligned = true);

/// Signed distance map of the aligned subject i to the mean surface, sampled on the subject
/// (vertices of its tessellation with options.resolution cells per quad side; exact closest points
/// on the mean, no cut-off; > 0 outside the mean), world frame = mean frame.
DistanceMap distanceToMean(const ShapeModel& model, const ManifoldSurface& subject, int i,
                           const ShapeStatisticsOptions& options = {});

struct ShapeReportOptions {
  int modesWritten = 3;        ///< modes written as surfaces/meshes at -2, +2 SD (at most the model's), >= 0
  /// PNG of the mean coloured by each written mode's +1 SD normal displacement
  /// (pictures/mean_mode<k>.png), and of each subject's map (pictures/<subject>.png, one common
  /// symmetric colour range); all seen obliquely between the mean's axes of least and middle spread.
  bool pictures = true;
  int pictureWidth = 640, pictureHeight = 480;
};

/// Writes into `dir` (created): mean.surface, mean.ply, mode<k>_minus2sd/plus2sd .surface and
/// .ply, modes.csv (mode, variance_mm2, sd_mm, explained, cumulative), scores.csv (subject, score
/// per mode, residual_rms_mm), alignment.csv (subject, 4x4 row-major, scale), maps/<subject>.ply and
/// .vtk (distance to the mean), pictures/*.png, model.json (all of the figures). Everything is
/// computed before the first file is written; each file atomically. Returns the files written.
/// k counts from 1; subject names become file names with characters other than letters, digits,
/// '-', '_' and '.' replaced by '_' (a clash gets "_<subject number>"). mean.ply carries, per
/// written mode, mode<k>_normal_mm and mode<k>_magnitude_mm (+1 SD displacement). Throws
/// InvalidInput for surfaces that do not match the model (count, topology) and on I/O errors.
std::vector<std::string> writeShapeReport(const std::string& dir, const ShapeModel& model,
                                          const std::vector<const ManifoldSurface*>& surfaces,
                                          const ShapeReportOptions& options = {});

}  // namespace carpus::analysis
