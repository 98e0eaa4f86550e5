// Hierarchical fit of a manifold surface to a bone point cloud (the seed paper's method, design.md 3,
// docs/fit.md): initial alignment of the generator (principal axes + scale, then similarity ICP),
// then level 1 (generator vertices), level 2 (manifold polyhedron vertices), level 3 (patch control
// points where enough data projects), each iterating closest-point projection + sparse least squares
// until the RMS change falls below a tolerance.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <string>
#include <vector>

#include "carpus/surface/error.h"
#include "carpus/surface/manifold_surface.h"
#include "carpus/surface/polyhedron.h"

namespace carpus::fit {

/// seed: point projection + linear least squares, per-patch fits at level 3 with the 5x5 grid of
///       tangent-plane constraints, no robust weights (the paper).
/// robust: the default - point-to-plane residuals with a small tangential part on levels 1 and 2, one
///       global sparse solve per level (level 3 blends the overlapping patches exactly),
///       Levenberg-Marquardt damping towards the current surface, Tukey weights on a MAD scale against
///       spurious interior points and outliers.
enum class Scheme { Seed, Robust };

struct FitOptions {
  int levels = 3;                  ///< fit levels: 1 generator, 2 + manifold vertices, 3 + control points
  Scheme scheme = Scheme::Robust;
  SurfaceOptions surface;          ///< refinement levels, k, patch degree and grid of the surface
  bool align = true;               ///< principal axes + similarity ICP before level 1
  int alignIterations = 15;        ///< similarity ICP iterations (after the multi-start)
  /// Alignment starts whose RMS is within this fraction of the best count as ties (a nearly symmetric
  /// bone turned by 180 degrees); of those, the one that turns the generator least is taken.
  double alignTies = 0.1;
  /// Robust scheme: the centroid constraints keep each vertex's umbrella vector (vertex minus the mean
  /// of its neighbours) near the aligned generator's own instead of near zero (the seed's), so that
  /// where data are missing the surface keeps the generator's curvature instead of flattening (a
  /// missing 2.5 mm cap: 0.187 -> 0.116 mm mean error); off by default: on complete phantom scans it
  /// changed the Hausdorff distances by -14% to +25% (docs/fit.md).
  bool shapePrior = false;
  double beta = 0.05;              ///< centroid (umbrella) constraint weight per vertex, relative to one data point
  double alphaC = 1.0;             ///< weight of the 5x5 patch grid constraints (seed scheme), 1 = one data point
  double smoothness = 1e-3;        ///< thin-plate weight on each patch's control grid at level 3
  double damping = 1e-3;           ///< LM damping (robust scheme), relative to the mean diagonal
  /// Robust scheme, levels 1 and 2: weight of the tangential part of each residual; 1 = point-to-point
  /// distance (the seed's), < 1 = mostly point-to-plane (squared-distance minimisation, Gauss-Newton-like
  /// convergence). Level 3 always uses the point-to-point distance.
  double tangentWeight = 1.0;
  double tolerance = 5e-3;         ///< stop the last level when |RMS change| < tolerance * RMS
  double coarseTolerance = 0;      ///< the same for a level that another level follows (at least tolerance)
  int maxIterations = 15;          ///< per level
  /// Level 3 takes at most this many iterations (0: maxIterations) and ends as converged when it has
  /// taken them, without the further iteration that would check the RMS change. On dense scans its
  /// first step reaches the noise floor and a second one is undone (docs/fit.md).
  int level3Iterations = 0;
  /// Robust scheme: chord steps, which solve with the factorisation of the level's last full solve (the
  /// new gradient, the old matrix; the same fixed point) instead of assembling and factorising again:
  /// level 3 after its first iteration, level 2 with point-to-plane residuals (tangentWeight < 1) once a
  /// step changed the RMS by less than 20% (a level-2 chord step that makes the fit worse is taken again
  /// as a full solve); false = a full solve in every iteration.
  bool chordSteps = true;
  /// Levels 1 and 2 fit a spatially even subsample of about this many points per polyhedron vertex
  /// (0 = all points; then the alignment uses all points too); level 3 and the reports use all points.
  int samplesPerVertex = 0;
  int minPointsPerPatch = 0;       ///< level 3 fits a patch only with at least this many points (0: grid^2)
  double tukey = 4.685;            ///< robust scheme: Tukey constant in MAD-sigmas
  double minSigma = 0.005;         ///< robust scheme: floor of the robust scale, mm
  /// Robust scheme: the Tukey weights judge each residual against the median residual of the data within
  /// a block of 3x3x3 cells of this size (mm) around it, so a feature the surface does not yet reach keeps
  /// its weight while a spurious point among surface points does not; 0 = plain residuals.
  double coherenceCell = 0.2;
  /// Robust scheme, surfaces with an open boundary: total weight, as a fraction of all data points'
  /// weight, of the rows that pull the boundary curve (4 samples per boundary edge) to its nearest
  /// data points, so that an open end stops where the data stop; 0 = off (the seed's fit).
  double boundaryWeight = 0.01;
  /// Points on the data's own open boundary (e.g. the boundary vertices of a bone mesh cut at the
  /// scan's field of view), or none. With an open generator, the alignment matches the surface's
  /// boundary to them and the boundary rows pull to them instead of to the nearest data. Ignored for a
  /// closed generator.
  Eigen::MatrixX3d dataBoundary;
  int coherenceMinPoints = 6;      ///< robust scheme: fewer points in the block = plain residual
  /// Gross outliers (stray points off the bone, e.g. a segmentation leak or a voxel far away): after the
  /// alignment, points farther from the aligned generator than both this factor times the median
  /// distance and half the cloud's median radius (from its coordinate-wise median) are left out of the
  /// levels, when they are at most 10% of the points; a warning counts them, FitResult::grossOutliers
  /// lists them, and `final`, `distances` and `feet` still cover every point. The alignment's principal
  /// axes also leave out points beyond 10 median radii. 0 = off (every point fitted, as before).
  double grossOutlierFactor = 20;
  int threads = 0;                 ///< 0 = all cores
  std::function<void(const std::string&)> progress;  ///< one line per level (may be empty)
};

/// The defaults keep the parameterisation of fits consistent across subjects (the shape statistics rely
/// on it). For one dense scan (10k-100k points, e.g. a segmented bone's mesh vertices) where accuracy
/// and time matter more: two refinement steps, point-to-plane levels 1 and 2 (tangentWeight 0.01) on
/// even subsamples of 40 points per vertex, coarse levels stopped at a 3% RMS change, one level-3
/// step (docs/fit.md).
FitOptions denseScanOptions();

/// Distances from the data points to the surface at the end of a level (mm).
struct LevelReport {
  int level = 0;         ///< 0 = alignment, 1..3, or the final report (the last level)
  int iterations = 0;    ///< the level's; the final report: the fitted levels' together (not the alignment's)
  double seconds = 0;    ///< the level's; the final report: the whole fit's (FitResult::seconds)
  double meanMm = 0, rmsMm = 0, p95Mm = 0, maxMm = 0;
  double ci95Mm = 0;     ///< half-width of the 95% confidence interval of the mean
  int patchesFitted = 0; ///< level 3 (and the final report after it): patches with enough data
};

struct FitResult {
  ManifoldSurface surface;
  Status status = Status::Success;
  std::string message;               ///< explanation when status != Success
  /// Alignment (if any; over every point) then one per fitted level (over the points fitted: without
  /// the gross outliers).
  std::vector<LevelReport> levels;
  LevelReport final;                 ///< the returned surface against every data point
  Eigen::VectorXd distances;         ///< unsigned data-to-surface distance per point (mm)
  std::vector<SurfacePoint> feet;    ///< foot point per data point
  /// Surface-to-data coverage: the fraction of the fitted surface's area farther than
  /// `uncoveredDistanceMm` (8% of the bounding-box diagonal of the fitted data, without gross outliers) from every data point. More than 1%
  /// adds a warning: data are missing there, or the generator has the wrong topology (a genus-1
  /// generator on a genus-0 bone keeps a ring through the bone; a genus-0 one on a ring spans its hole).
  double uncoveredFraction = 0;
  double uncoveredDistanceMm = 0;
  std::vector<std::string> warnings;
  double seconds = 0;
  std::vector<int> grossOutliers;    ///< rows left out of the levels as gross outliers (FitOptions), ascending
};

/// Fits `generator`'s manifold surface to `points` (n x 3, mm, n >= 20). Throws InvalidInput for bad
/// input (too few points, non-finite rows, bad options); numerical trouble comes back as a status.
FitResult fitSurface(const Eigen::MatrixX3d& points, const Polyhedron& generator, const FitOptions& options = {});

/// Distance statistics of a set of unsigned distances.
LevelReport distanceStatistics(const Eigen::VectorXd& distances);

}  // namespace carpus::fit
