// Pictures of per-vertex scalars (distance maps) on triangle meshes, rendered by carpus itself: a
// software rasterizer (orthographic, z-buffered, supersampled) with a colour map, iso-lines, grey
// context meshes, a colour-bar legend and a title in a built-in bitmap font; PNG output. No OpenGL,
// no window system. See docs/pictures.md.
//
// Conventions: positions in mm; pixel coordinates x to the right, y down, pixel (x, y) covers
// [x, x+1) x [y, y+1) and its centre is (x + 0.5, y + 0.5); images are row-major, top row first.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

namespace carpus::analysis {

/// An 8-bit sRGB colour.
struct Rgb {
  std::uint8_t r = 0, g = 0, b = 0;
  friend bool operator==(Rgb a, Rgb b) { return a.r == b.r && a.g == b.g && a.b == b.b; }
  friend bool operator!=(Rgb a, Rgb b) { return !(a == b); }
};

/// An 8-bit RGB image: `rgb` holds width * height * 3 bytes, row-major, top row first.
struct Image {
  int width = 0, height = 0;
  std::vector<std::uint8_t> rgb;

  /// A width x height image filled with `fill`.
  static Image filled(int width, int height, Rgb fill);
  /// Colour of pixel (x, y); throws InvalidInput when (x, y) is outside the image.
  Rgb at(int x, int y) const;
  /// Sets pixel (x, y); pixels outside the image are ignored (clipping).
  void set(int x, int y, Rgb colour);
};

/// Colour of a value whose data is missing (NaN): a neutral mid grey.
inline constexpr Rgb kNoDataColour{128, 128, 128};

/// Colour maps for distance pictures.
enum class ColorMap {
  /// For signed distances: dark red (lo, penetration/contact) -> white at (lo + hi) / 2 -> dark blue
  /// (hi); ColorBrewer RdBu. Use a range symmetric about 0 so that white marks 0.
  Diverging,
  /// For unsigned distances: a reversed Turbo (Google's rainbow-like perceptual map): dark red at lo
  /// (contact), through orange, yellow, green and cyan, to dark blue at hi (far).
  Sequential,
};

/// Colour of `value` in [lo, hi] under `map`; values outside the range clamp to its ends; NaN gives
/// kNoDataColour. Throws InvalidInput unless lo < hi, both finite.
Rgb colorize(double value, double lo, double hi, ColorMap map);

/// A grey mesh drawn for context (e.g. the neighbouring bones), shaded like the main mesh.
struct ContextMesh {
  Eigen::MatrixX3d vertices;  ///< #V x 3, mm
  Eigen::MatrixX3i faces;     ///< #F x 3, 0-based vertex indices
  Rgb colour{205, 205, 205};  ///< unshaded colour
};

/// How a picture is drawn. Sizes in pixels of the final image.
struct RenderOptions {
  int width = 800, height = 600;                               ///< image size, each in [16, 8192]
  Eigen::Vector3d viewDirection = -Eigen::Vector3d::UnitZ();   ///< the camera looks along this (any length > 0)
  Eigen::Vector3d up = Eigen::Vector3d::UnitY();               ///< appears upwards; must not be parallel to viewDirection
  double lo = 0, hi = 3;                                       ///< colour-map range (value units, mm), lo < hi
  ColorMap map = ColorMap::Sequential;
  std::vector<double> isoValues;                               ///< values drawn as thin dark lines (e.g. {1, 2} mm)
  double isoLineWidth = 1.5;                                   ///< px, in (0, 16]
  Rgb isoColour{25, 25, 25};
  std::string title;                                           ///< centred above the picture; none when empty
  std::string legendLabel = "distance (mm)";                   ///< above the colour bar
  bool legend = true;                                          ///< colour bar with tick labels on the right
  double margin = 0.05;                                        ///< free border around the meshes, fraction of the drawing area, [0, 0.45]
  int supersample = 2;                                         ///< coverage samples per pixel along x and y (anti-aliasing), [1, 4]
  bool lighting = true;                                        ///< Lambert shading with a light at the camera; false: flat colours
  double ambient = 0.3;                                        ///< shade of a surface seen edge-on, [0, 1]; facing the camera = 1
  bool smoothNormals = true;                                   ///< area-weighted vertex normals (Gouraud); false: face normals
  bool cullBackFaces = false;                                  ///< skip faces turned away (faces counter-clockwise seen from
                                                               ///< outside): same picture for closed meshes, about half the work
  int textScale = 0;                                           ///< integer magnification of the 5x9 px font; 0: from the image height
  Rgb background{255, 255, 255};
  Rgb textColour{20, 20, 20};
};

/// Orthographic camera of a picture: world point (mm) -> pixel coordinates.
struct ViewProjection {
  Eigen::Vector3d right = Eigen::Vector3d::UnitX();     ///< unit; image x grows along it
  Eigen::Vector3d up = Eigen::Vector3d::UnitY();        ///< unit, orthogonal to right; image y shrinks along it
  Eigen::Vector3d forward = -Eigen::Vector3d::UnitZ();  ///< unit viewing direction; right = forward x up
  double pixelsPerMm = 1;
  Eigen::Vector2d origin = Eigen::Vector2d::Zero();     ///< pixel coordinates of the world origin

  /// Pixel coordinates (x right, y down, continuous) of world point p.
  Eigen::Vector2d toPixel(const Eigen::Vector3d& p) const;
  /// Distance of p along the viewing direction (smaller = nearer the camera).
  double depth(const Eigen::Vector3d& p) const { return p.dot(forward); }
};

/// A rectangle of pixels [x, x + width) x [y, y + height).
struct PixelRect {
  int x = 0, y = 0, width = 0, height = 0;
  bool empty() const { return width <= 0 || height <= 0; }
  bool contains(int px, int py) const { return px >= x && px < x + width && py >= y && py < y + height; }
};

/// Where renderDistanceMap puts things: the meshes are fitted (with the margin) into `plot`; the
/// colour bar runs from hi (top row) to lo (bottom row) inside `colorBar` (empty without legend);
/// the title is centred in `titleBand` (empty without title). A legend wider than half the image or a
/// title taller than a third of it (tiny images) is left out.
struct RenderLayout {
  PixelRect plot, colorBar, titleBand;
  int textScale = 1;  ///< the font magnification used
  ViewProjection view;
};

/// The layout renderDistanceMap uses for these meshes and options (same validation, same throws).
RenderLayout renderLayout(const Eigen::MatrixX3d& V, const Eigen::MatrixX3i& F, const Eigen::VectorXd& values,
                          const RenderOptions& options, const std::vector<ContextMesh>& context = {});

/// Renders triangles (V: #V x 3 mm, F: #F x 3 indices) coloured by the per-vertex `values` (#V; NaN
/// allowed = no data, drawn kNoDataColour): the value is interpolated linearly to each pixel centre
/// (not the colour, so bands and iso-lines stay sharp), then mapped with options.map over [lo, hi] and
/// shaded; both triangle orientations are drawn (unless cullBackFaces). Edges are anti-aliased by
/// options.supersample^2 coverage samples per pixel. Context meshes are drawn in their grey into the
/// same depth buffer. Orthographic along options.viewDirection, all meshes fitted into the picture.
/// Throws InvalidInput naming the offending size, index, vertex or option.
Image renderDistanceMap(const Eigen::MatrixX3d& V, const Eigen::MatrixX3i& F, const Eigen::VectorXd& values,
                        const RenderOptions& options, const std::vector<ContextMesh>& context = {});

/// Draws `text` with the built-in 5x9 px bitmap font magnified by `scale` (>= 1), top-left corner of
/// the first glyph cell (6 x 10 px per character, times scale) at (x, y); clips at the image border.
/// Supported: A-Z a-z 0-9 space . , - + ( ) _ : / % = ' [ ] < > ? ! # * |; others draw as '?'.
void drawText(Image& image, int x, int y, const std::string& text, int scale, Rgb colour);
/// Width in pixels of `text` drawn by drawText at `scale` (without the trailing 1-column gap).
int textWidth(const std::string& text, int scale);

/// Writes `image` as an 8-bit RGB PNG, atomically (the target is replaced only when complete).
/// Throws InvalidInput naming the path when it cannot be written or the image is malformed.
void writePng(const std::string& path, const Image& image);

}  // namespace carpus::analysis
