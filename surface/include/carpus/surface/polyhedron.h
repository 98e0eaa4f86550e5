// Polyhedron: an oriented 2-manifold polygon mesh (any genus, closed or with boundary) with half-edge
// connectivity, validated when built. It is both the generator polyhedron a user makes and the
// all-quad manifold polyhedron produced by Catmull-Clark refinement (subdivision.h).
// Topology and positions are kept apart: the connectivity never changes after construction.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "carpus/surface/mesh.h"

namespace carpus {

/// Half-edge connectivity of an oriented 2-manifold polygon mesh.
/// Half-edge h runs from vertex origin(h) to origin(next(h)) inside face face(h); faces are
/// counter-clockwise seen from outside. twin(h) == -1 on the boundary.
class PolyhedronTopology {
 public:
  /// Builds and validates the connectivity of `faces` over `nVertices` vertices. Throws InvalidInput
  /// naming `context` (e.g. the file) and the element: index out of range, face with < 3 vertices or
  /// a repeated vertex, non-manifold edge, inconsistent orientation, non-manifold vertex, isolated
  /// vertex, no faces.
  PolyhedronTopology(int nVertices, const std::vector<std::vector<int>>& faces,
                     const std::string& context = "polyhedron");

  // --- counts
  int nVertices() const { return nVertices_; }
  int nFaces() const { return static_cast<int>(faceHalfedge_.size()); }
  int nHalfedges() const { return static_cast<int>(origin_.size()); }
  int nEdges() const { return nEdges_; }
  int nBoundaryLoops() const { return nBoundaryLoops_; }
  int eulerCharacteristic() const { return nVertices_ - nEdges_ + nFaces(); }
  /// Genus of the (connected or not) orientable surface: sum over components of (2 - chi - b) / 2.
  int genus() const { return genus_; }
  int nComponents() const { return nComponents_; }
  bool isClosed() const { return nBoundaryLoops_ == 0; }
  bool isAllQuads() const;

  // --- half-edge access
  int origin(int h) const { return origin_[h]; }
  int target(int h) const { return origin_[next_[h]]; }
  int next(int h) const { return next_[h]; }
  int prev(int h) const { return prev_[h]; }
  int twin(int h) const { return twin_[h]; }
  int face(int h) const { return face_[h]; }
  int edge(int h) const { return edge_[h]; }
  /// Counter-clockwise next outgoing half-edge around origin(h), or -1 at the boundary.
  int ccwOutgoing(int h) const { return twin_[prev_[h]]; }

  // --- faces
  int faceHalfedge(int f) const { return faceHalfedge_[f]; }
  int faceDegree(int f) const { return faceDegree_[f]; }
  /// Vertices of face f in counter-clockwise order, starting at origin(faceHalfedge(f)).
  std::vector<int> faceVertices(int f) const;
  const std::vector<std::vector<int>>& faces() const { return faces_; }

  // --- vertices
  bool isBoundaryVertex(int v) const { return boundaryVertex_[v]; }
  /// Number of incident faces of v.
  int valence(int v) const { return valence_[v]; }
  /// Outgoing half-edges of v in counter-clockwise order; for a boundary vertex the first one is the
  /// boundary half-edge leaving v (twin == -1), so the faces run from one boundary edge to the other.
  std::vector<int> outgoingHalfedges(int v) const;
  /// One outgoing half-edge of v (the first of outgoingHalfedges(v)).
  int vertexHalfedge(int v) const { return vertexHalfedge_[v]; }

  // --- edges
  int edgeHalfedge(int e) const { return edgeHalfedge_[e]; }
  bool isBoundaryEdge(int e) const { return twin_[edgeHalfedge_[e]] < 0; }

 private:
  int nVertices_ = 0;
  int nEdges_ = 0;
  int nBoundaryLoops_ = 0;
  int nComponents_ = 0;
  int genus_ = 0;
  std::vector<std::vector<int>> faces_;
  std::vector<int> origin_, next_, prev_, twin_, face_, edge_;
  std::vector<int> faceHalfedge_, faceDegree_;
  std::vector<int> vertexHalfedge_, valence_;
  std::vector<char> boundaryVertex_;
  std::vector<int> edgeHalfedge_;
};

/// A polyhedron: validated topology plus vertex positions (mm).
struct Polyhedron {
  PolyhedronTopology topology;
  Eigen::MatrixX3d positions;

  /// Validates `mesh` (topology as PolyhedronTopology, finite coordinates, non-degenerate faces) and
  /// builds the polyhedron. Errors name `context` and the element.
  static Polyhedron fromMesh(const PolygonMesh& mesh, const std::string& context = "polyhedron");
  PolygonMesh toMesh() const;
};

/// Reads a generator polyhedron from OBJ, OFF, PLY, STL or VTK and validates it (Polyhedron::fromMesh
/// with the file name as context).
Polyhedron readPolyhedron(const std::string& path);

}  // namespace carpus
