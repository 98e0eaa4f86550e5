// ManifoldSurface: the smooth C^k surface of a generator polyhedron (design.md 2, docs/surface.md).
// generator polyhedron --(L Catmull-Clark steps, matrix R)--> manifold polyhedron (all quads)
//   --> one chart per manifold vertex, C^k blends, one B-spline patch E_v per chart.
// S(p) = sum_v b_v(w_v(p)) E_v(w_v(p)) / sum_v b_v(w_v(p)) over the four corner charts of p's quad.
// The topology (polyhedra, atlas, default-patch operators) is built once and shared; the geometry is
// three arrays: generator vertices, manifold vertices (default R * generator) and control points
// (default F * manifold vertices). S is linear in the control points, hence in either vertex set
// while the control points are at their default.
#pragma once

#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <memory>
#include <utility>
#include <vector>

#include "carpus/surface/chart_atlas.h"
#include "carpus/surface/polyhedron.h"
#include "carpus/surface/subdivision.h"
#include "carpus/surface/surface_point.h"

namespace carpus {

using ControlPoints = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

struct SurfaceOptions {
  int levels = 1;             ///< Catmull-Clark steps from generator to manifold polyhedron, >= 1
  int k = 2;                  ///< continuity C^k of the surface: >= 1, or kSmoothInfinity
  int degree = 0;             ///< patch degree p >= k+1; 0 = k+1 (5 for C^inf)
  int grid = 0;               ///< control points per patch direction m > p; 0 = p+2 (p+1 for C^inf)
  double blendInner = 0.4;    ///< r0: blend is 1 for |w| <= r0
  double blendOuter = 0.95;   ///< r1 < 1: blend is 0 for |w| >= r1 (keeps chart centres out of others' support)
  int limitDepth = 3;         ///< default patches fit Catmull-Clark limit samples on a 2^-depth grid
  double smoothing = 1e-6;    ///< thin-plate weight on the control grid in every patch fit
};

/// The shared, immutable part of a manifold surface.
struct SurfaceTopology {
  SurfaceOptions options;         ///< resolved (degree, grid filled in)
  PolyhedronTopology generator;
  PolyhedronTopology manifold;
  SparseMatrix refinement;        ///< R: #manifold vertices x #generator vertices
  ChartAtlas atlas;
  /// Default patch operator of chart v: control points of v = patchOperator[v] * V_manifold.rows(patchColumns[v]).
  std::vector<Eigen::MatrixXd> patchOperator;
  std::vector<std::vector<int>> patchColumns;
  /// patchBlockColumn[v][b * patchColumns[v].size() + c]: 1 when column c of patchOperator[v] has a
  /// non-zero on the (degree + 1)^2 block of control points that knot span b = iu (grid - degree) + iv weights.
  std::vector<std::vector<char>> patchBlockColumn;

  int nControlPerPatch() const { return options.grid * options.grid; }
  int nControlPoints() const { return atlas.nCharts() * nControlPerPatch(); }
};

/// Thin-plate energy of an m x m control grid: the m^2 x m^2 matrix of the sum of squared second
/// differences along i, along j, and (times 2) mixed. The smoothness term of every patch fit.
Eigen::MatrixXd controlGridThinPlate(int m);

/// Build the topology: validates options (throws InvalidInput). The last topologies built are kept
/// (by the generator's connectivity and the resolved options) and returned again for the same
/// generator connectivity and options: positions do not enter the topology. Thread-safe.
std::shared_ptr<const SurfaceTopology> buildSurfaceTopology(const PolyhedronTopology& generator,
                                                            const SurfaceOptions& options = {});

/// How many topologies buildSurfaceTopology keeps by default (about 5 MB each for a carpal generator
/// refined twice).
inline constexpr std::size_t kSurfaceTopologyCacheCapacity = 8;

/// How many topologies buildSurfaceTopology keeps; 0 = none (every call builds; setting 0 also empties
/// the cache). Surfaces keep their own topology alive regardless.
void setSurfaceTopologyCacheCapacity(std::size_t entries);

/// Position and derivatives at a surface point, with respect to the local coordinates (x, y) of the
/// evaluation: either the quad's (s, t) or a chart's (Re w, Im w).
struct SurfaceJet {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Vector3d du = Eigen::Vector3d::Zero(), dv = Eigen::Vector3d::Zero();
  Eigen::Vector3d duu = Eigen::Vector3d::Zero(), duv = Eigen::Vector3d::Zero(),
                  dvv = Eigen::Vector3d::Zero();
};

/// Differential geometry at a point: unit outward normal (s x t orientation) and principal curvatures
/// (k1 >= k2, 1/mm, positive where the surface bends away from the normal, e.g. 1/R on a sphere of
/// radius R with outward normals) with unit principal directions.
struct SurfaceGeometry {
  Eigen::Vector3d position, normal;
  double k1 = 0, k2 = 0;
  Eigen::Vector3d d1, d2;
  double meanCurvature() const { return 0.5 * (k1 + k2); }
  double gaussianCurvature() const { return k1 * k2; }
};

/// Sparse linear weights: position = sum weight * x[index].
using SparseWeights = std::vector<std::pair<int, double>>;

class ManifoldSurface {
 public:
  /// The default surface of a generator polyhedron: manifold vertices R * V, control points on the
  /// Catmull-Clark limit surface.
  static ManifoldSurface fromGenerator(const Polyhedron& generator, const SurfaceOptions& options = {});
  /// A surface over a given topology with explicit geometry (e.g. read from a file). Checks sizes.
  ManifoldSurface(std::shared_ptr<const SurfaceTopology> topology, Eigen::MatrixX3d generatorPositions,
                  Eigen::MatrixX3d manifoldPositions, ControlPoints controlPoints);

  // --- structure
  const SurfaceTopology& topology() const { return *topology_; }
  std::shared_ptr<const SurfaceTopology> sharedTopology() const { return topology_; }
  const ChartAtlas& atlas() const { return topology_->atlas; }
  int nQuads() const { return topology_->manifold.nFaces(); }
  int nCharts() const { return topology_->atlas.nCharts(); }
  const SurfaceOptions& options() const { return topology_->options; }

  // --- geometry
  const Eigen::MatrixX3d& generatorPositions() const { return generatorPositions_; }
  const Eigen::MatrixX3d& manifoldPositions() const { return manifoldPositions_; }
  const ControlPoints& controlPoints() const { return controlPoints_; }
  /// Sets the generator vertices; manifold vertices and control points go to their defaults.
  void setGeneratorPositions(const Eigen::MatrixX3d& V);
  /// Sets the manifold vertices; control points go to their default F * V.
  void setManifoldPositions(const Eigen::MatrixX3d& V);
  /// Sets all control points (#charts * grid^2 rows; row = chart * grid^2 + i * grid + j).
  void setControlPoints(const ControlPoints& G);
  /// Default control points of the given manifold vertices.
  ControlPoints defaultControlPoints(const Eigen::MatrixX3d& manifoldVertices) const;

  // --- evaluation (p must be valid: quad in range, s, t in [0, 1])
  Eigen::Vector3d position(const SurfacePoint& p) const;
  /// Position and derivatives up to `order` (0, 1 or 2) w.r.t. the quad's (s, t). Singular at a corner
  /// that is an extraordinary vertex (valence != 4), where (s, t) is not a regular parameterisation.
  SurfaceJet evaluate(const SurfacePoint& p, int order = 2) const;
  /// Position and derivatives w.r.t. the chart coordinates (Re w, Im w) of corner `corner` (0..3) of
  /// p.quad: a regular parameterisation wherever that chart's blend is non-zero.
  SurfaceJet evaluateInChart(const SurfacePoint& p, int corner, int order = 2) const;
  /// Unit normal, principal curvatures and directions (computed in the nearest corner's chart).
  SurfaceGeometry geometry(const SurfacePoint& p) const;
  Eigen::Vector3d normal(const SurfacePoint& p) const;

  // --- linear weights of S(p) (the fit's design-matrix rows)
  SparseWeights controlPointWeights(const SurfacePoint& p) const;
  /// Valid while the control points are the default F * manifold vertices.
  SparseWeights manifoldVertexWeights(const SurfacePoint& p) const;
  /// Valid while manifold vertices and control points are at their defaults from the generator.
  SparseWeights generatorVertexWeights(const SurfacePoint& p) const;

  /// Nearest corner (smallest |z|) of p within its quad: 0 (s, t < 1/2), 1 (s >= 1/2 > t), 2 (both >= 1/2)
  /// or 3. Inline and without branches (the closest-point loop calls it per iteration, and a branch on
  /// random (s, t) mispredicts half the time).
  static int nearestCorner(const SurfacePoint& p) {
    const int i = static_cast<int>(!(p.s < 0.5)) + 2 * static_cast<int>(!(p.t < 0.5));
    return (0x2310 >> (4 * i)) & 0xf;  // i = 0, 1, 2, 3 -> corner 0, 1, 3, 2
  }

  /// The grid^2 tensor-product B-spline basis values of a patch at chart coordinate w (entry i * grid + j
  /// belongs to control point (i, j)): E_v(w) = sum basis_ij * control point (v, i, j).
  Eigen::VectorXd patchBasis(Complex w) const;

 private:
  std::shared_ptr<const SurfaceTopology> topology_;
  Eigen::MatrixX3d generatorPositions_, manifoldPositions_;
  ControlPoints controlPoints_;
};

}  // namespace carpus
