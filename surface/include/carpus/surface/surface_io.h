// The carpus surface file (.surface): a versioned, line-oriented text format holding everything
// that defines a manifold surface - the generator polyhedron, the options (refinement levels, k,
// patch degree and grid, blend radii, limit-sampling depth, smoothing) and the three geometry arrays
// (generator vertices, manifold vertices, control points). Reals are C99 hexadecimal floats, so a
// write/read round trip is bit-exact. Layout: docs/surface.md, "Surface file".
#pragma once

#include <string>

#include "carpus/surface/manifold_surface.h"

namespace carpus {

/// Writes S atomically (temporary file + rename). Throws InvalidInput naming the path on failure.
void writeSurface(const std::string& path, const ManifoldSurface& S);

/// Reads a surface file; rejects truncated, malformed or inconsistent files with an InvalidInput
/// naming the path and line.
ManifoldSurface readSurface(const std::string& path);

/// Same as the file functions, on a string (name starts error messages).
std::string formatSurface(const ManifoldSurface& S);
ManifoldSurface parseSurface(const std::string& content, const std::string& name);

}  // namespace carpus
