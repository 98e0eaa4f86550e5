// Catmull-Clark refinement with its linear operators: refined vertices = S * coarse vertices.
// The generator polyhedron refined L >= 1 times is the manifold polyhedron (all quads); the product
// of the steps is the refinement matrix R. Boundary edges follow the cubic B-spline boundary rules
// (boundary curve = uniform cubic B-spline of the boundary vertices; no corners are kept sharp).
#pragma once

#include <Eigen/SparseCore>
#include <vector>

#include "carpus/surface/polyhedron.h"
#include "carpus/surface/surface_point.h"

namespace carpus {

using SparseMatrix = Eigen::SparseMatrix<double, Eigen::RowMajor>;

/// One Catmull-Clark step. New vertex order: vertex points (one per old vertex), edge points (one per
/// edge, edge index order), face points (one per face). Face f of degree d yields d quads, created in
/// face order; quad i of face f has corners (vertex point of corner i, edge point of edge i->i+1,
/// face point, edge point of edge i-1->i).
struct SubdivisionStep {
  PolyhedronTopology topology;
  SparseMatrix matrix;  ///< #new x #old
};
SubdivisionStep catmullClarkStep(const PolyhedronTopology& coarse);

/// `levels` >= 1 steps: the refined topology and R = S_L ... S_1 (#refined x #coarse).
SubdivisionStep catmullClark(const PolyhedronTopology& coarse, int levels);

/// Limit-position stencils of an all-quad polyhedron: row v gives the Catmull-Clark limit of vertex v
/// (interior valence n: (n^2 v + 4 sum edge neighbours + sum diagonal neighbours) / (n (n + 5));
/// boundary: (b_prev + 4 v + b_next) / 6).
SparseMatrix limitStencils(const PolyhedronTopology& quads);

/// Exact samples of the Catmull-Clark limit surface of an all-quad polyhedron at the dyadic sites
/// (i / 2^depth, j / 2^depth) of every quad: position(sites[r]) = weights.row(r) * V.
/// Every site appears once (sites on shared edges and vertices are tagged with one of their quads).
struct LimitSamples {
  std::vector<SurfacePoint> sites;
  SparseMatrix weights;  ///< #sites x #vertices of the all-quad polyhedron
};
LimitSamples sampleLimitSurface(const PolyhedronTopology& quads, int depth);

}  // namespace carpus
