// Software rasterizer for distance pictures (render.h): triangle setup in double, edge functions with
// the top-left rule, per band of image rows a depth buffer of triangle ids at `supersample`^2 samples
// per pixel, then deferred shading once per triangle per pixel (value -> colour map, Lambert,
// anti-aliased iso-lines) weighted by the triangle's share of the pixel's samples (multisample
// anti-aliasing); legend and title drawn at the final resolution with a built-in bitmap font.
#include "carpus/analysis/render.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <ostream>

#include "carpus/surface/atomic_file.h"
#include "carpus/surface/error.h"

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

// stb_image_write: the only implementation in carpus, with internal linkage (STATIC) so that it
// cannot clash with another copy in a program that links carpus.
#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wconversion"
#pragma GCC diagnostic ignored "-Wsign-conversion"
#pragma GCC diagnostic ignored "-Wshadow"
#pragma GCC diagnostic ignored "-Wunused-function"
#pragma GCC diagnostic ignored "-Wmissing-field-initializers"
#pragma GCC diagnostic ignored "-Wdouble-promotion"
#endif
#define STB_IMAGE_WRITE_STATIC
#define STB_IMAGE_WRITE_IMPLEMENTATION
#include <stb/stb_image_write.h>
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif

namespace carpus::analysis {

// ---------------------------------------------------------------------------------------------
// Image

Image Image::filled(int width, int height, Rgb fill) {
  if (width < 0 || height < 0) CARPUS_THROW_INPUT("image size ", width, " x ", height, " is negative");
  Image im;
  im.width = width;
  im.height = height;
  im.rgb.resize(static_cast<std::size_t>(width) * static_cast<std::size_t>(height) * 3);
  for (std::size_t i = 0; i < im.rgb.size(); i += 3) {
    im.rgb[i] = fill.r;
    im.rgb[i + 1] = fill.g;
    im.rgb[i + 2] = fill.b;
  }
  return im;
}

Rgb Image::at(int x, int y) const {
  if (x < 0 || y < 0 || x >= width || y >= height)
    CARPUS_THROW_INPUT("pixel (", x, ", ", y, ") is outside the ", width, " x ", height, " image");
  const std::size_t i = (static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x)) * 3;
  return {rgb[i], rgb[i + 1], rgb[i + 2]};
}

void Image::set(int x, int y, Rgb colour) {
  if (x < 0 || y < 0 || x >= width || y >= height) return;
  const std::size_t i = (static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x)) * 3;
  rgb[i] = colour.r;
  rgb[i + 1] = colour.g;
  rgb[i + 2] = colour.b;
}

// ---------------------------------------------------------------------------------------------
// Colour maps

namespace {

// [0, 1] -> 0..255, rounded (values outside clamp).
double clamp01(double c) { return c > 0 ? (c < 1 ? c : 1.0) : 0.0; }  // NaN -> 0
std::uint8_t toByte(double c) { return static_cast<std::uint8_t>(clamp01(c) * 255.0 + 0.5); }

// A colour with channels in [0, 1] before rounding; the renderer shades these, colorize() rounds them.
struct Colour {
  double r, g, b;
};
Rgb toRgb(const Colour& c) { return {toByte(c.r), toByte(c.g), toByte(c.b)}; }
Colour toColour(Rgb c) { return {c.r / 255.0, c.g / 255.0, c.b / 255.0}; }

// ColorBrewer RdBu (11 classes), from red (t = 0) to blue (t = 1).
constexpr std::array<std::array<double, 3>, 11> kRdBu{{
    {0x67, 0x00, 0x1f}, {0xb2, 0x18, 0x2b}, {0xd6, 0x60, 0x4d}, {0xf4, 0xa5, 0x82},
    {0xfd, 0xdb, 0xc7}, {0xf7, 0xf7, 0xf7}, {0xd1, 0xe5, 0xf0}, {0x92, 0xc5, 0xde},
    {0x43, 0x93, 0xc3}, {0x21, 0x66, 0xac}, {0x05, 0x30, 0x61},
}};

Colour diverging(double t) {
  const double x = t * double(kRdBu.size() - 1);
  const int i = std::min(static_cast<int>(x), static_cast<int>(kRdBu.size()) - 2);
  const double f = x - i;
  const auto& a = kRdBu[static_cast<std::size_t>(i)];
  const auto& b = kRdBu[static_cast<std::size_t>(i) + 1];
  return {((1 - f) * a[0] + f * b[0]) / 255.0, ((1 - f) * a[1] + f * b[1]) / 255.0, ((1 - f) * a[2] + f * b[2]) / 255.0};
}

// Turbo (Google, 2019), polynomial approximation by its author; x in [0, 1] from dark blue to dark red.
Colour turbo(double x) {
  const double r = 0.13572138 + x * (4.61539260 + x * (-42.66032258 + x * (132.13108234 + x * (-152.94239396 + x * 59.28637943))));
  const double g = 0.09140261 + x * (2.19418839 + x * (4.84296658 + x * (-14.18503333 + x * (4.27729857 + x * 2.82956604))));
  const double b = 0.10667330 + x * (12.64194608 + x * (-60.58204836 + x * (110.36276771 + x * (-89.90310912 + x * 27.34824973))));
  return {clamp01(r), clamp01(g), clamp01(b)};
}

// Part of Turbo used by ColorMap::Sequential: its darkest ends are left out, so that shaded
// surfaces near lo and hi keep their hue.
constexpr double kTurboHigh = 0.95, kTurboLow = 0.05;

Colour colourOf(double value, double lo, double hi, ColorMap map) {
  if (std::isnan(value)) return toColour(kNoDataColour);
  const double t = clamp01((value - lo) / (hi - lo));
  switch (map) {
    case ColorMap::Diverging: return diverging(t);
    case ColorMap::Sequential: return turbo(kTurboHigh - (kTurboHigh - kTurboLow) * t);
  }
  return toColour(kNoDataColour);
}

void checkRange(double lo, double hi) {
  if (!std::isfinite(lo) || !std::isfinite(hi) || !(lo < hi))
    CARPUS_THROW_INPUT("colour-map range [", lo, ", ", hi, "] is invalid; expected finite lo < hi");
}

}  // namespace

Rgb colorize(double value, double lo, double hi, ColorMap map) {
  checkRange(lo, hi);
  return toRgb(colourOf(value, lo, hi, map));
}

// ---------------------------------------------------------------------------------------------
// Bitmap font: 5 x 9 px glyphs (rows 0-6 capitals and digits, 7-8 descenders), one byte per row,
// bit 4 = leftmost column. Characters 32..126; the unsupported ones repeat the '?' glyph.

namespace {

constexpr int kGlyphW = 5, kGlyphH = 9, kCellW = 6, kCellH = 10, kCapH = 7;

constexpr std::uint8_t kFont[95][kGlyphH] = {
    {0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00},  // space
    {0x04, 0x04, 0x04, 0x04, 0x04, 0x00, 0x04, 0x00, 0x00},  // !
    {0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04, 0x00, 0x00},  // ? (unsupported)
    {0x0A, 0x0A, 0x1F, 0x0A, 0x1F, 0x0A, 0x0A, 0x00, 0x00},  // #
    {0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04, 0x00, 0x00},  // ? (unsupported)
    {0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03, 0x00, 0x00},  // %
    {0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04, 0x00, 0x00},  // ? (unsupported)
    {0x04, 0x04, 0x08, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00},  // '
    {0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02, 0x00, 0x00},  // (
    {0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08, 0x00, 0x00},  // )
    {0x00, 0x04, 0x15, 0x0E, 0x15, 0x04, 0x00, 0x00, 0x00},  // *
    {0x00, 0x04, 0x04, 0x1F, 0x04, 0x04, 0x00, 0x00, 0x00},  // +
    {0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C, 0x04, 0x08},  // ,
    {0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00, 0x00, 0x00},  // -
    {0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C, 0x00, 0x00},  // .
    {0x00, 0x01, 0x02, 0x04, 0x08, 0x10, 0x00, 0x00, 0x00},  // /
    {0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E, 0x00, 0x00},  // 0
    {0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E, 0x00, 0x00},  // 1
    {0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F, 0x00, 0x00},  // 2
    {0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E, 0x00, 0x00},  // 3
    {0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02, 0x00, 0x00},  // 4
    {0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E, 0x00, 0x00},  // 5
    {0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E, 0x00, 0x00},  // 6
    {0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08, 0x00, 0x00},  // 7
    {0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E, 0x00, 0x00},  // 8
    {0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C, 0x00, 0x00},  // 9
    {0x00, 0x0C, 0x0C, 0x00, 0x0C, 0x0C, 0x00, 0x00, 0x00},  // :
    {0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04, 0x00, 0x00},  // ? (unsupported)
    {0x02, 0x04, 0x08, 0x10, 0x08, 0x04, 0x02, 0x00, 0x00},  // <
    {0x00, 0x00, 0x1F, 0x00, 0x1F, 0x00, 0x00, 0x00, 0x00},  // =
    {0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08, 0x00, 0x00},  // >
    {0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04, 0x00, 0x00},  // ?
    {0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04, 0x00, 0x00},  // ? (unsupported)
    {0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11, 0x00, 0x00},  // A
    {0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E, 0x00, 0x00},  // B
    {0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E, 0x00, 0x00},  // C
    {0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C, 0x00, 0x00},  // D
    {0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F, 0x00, 0x00},  // E
    {0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10, 0x00, 0x00},  // F
    {0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F, 0x00, 0x00},  // G
    {0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11, 0x00, 0x00},  // H
    {0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E, 0x00, 0x00},  // I
    {0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C, 0x00, 0x00},  // J
    {0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11, 0x00, 0x00},  // K
    {0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F, 0x00, 0x00},  // L
    {0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11, 0x00, 0x00},  // M
    {0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11, 0x00, 0x00},  // N
    {0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E, 0x00, 0x00},  // O
    {0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10, 0x00, 0x00},  // P
    {0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D, 0x00, 0x00},  // Q
    {0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11, 0x00, 0x00},  // R
    {0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E, 0x00, 0x00},  // S
    {0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04, 0x00, 0x00},  // T
    {0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E, 0x00, 0x00},  // U
    {0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04, 0x00, 0x00},  // V
    {0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A, 0x00, 0x00},  // W
    {0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11, 0x00, 0x00},  // X
    {0x11, 0x11, 0x0A, 0x04, 0x04, 0x04, 0x04, 0x00, 0x00},  // Y
    {0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F, 0x00, 0x00},  // Z
    {0x0E, 0x08, 0x08, 0x08, 0x08, 0x08, 0x0E, 0x00, 0x00},  // [
    {0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04, 0x00, 0x00},  // backslash, as ?
    {0x0E, 0x02, 0x02, 0x02, 0x02, 0x02, 0x0E, 0x00, 0x00},  // ]
    {0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04, 0x00, 0x00},  // ? (unsupported)
    {0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x1F, 0x00},  // _
    {0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04, 0x00, 0x00},  // ? (unsupported)
    {0x00, 0x00, 0x0E, 0x01, 0x0F, 0x11, 0x0F, 0x00, 0x00},  // a
    {0x10, 0x10, 0x16, 0x19, 0x11, 0x11, 0x1E, 0x00, 0x00},  // b
    {0x00, 0x00, 0x0E, 0x10, 0x10, 0x11, 0x0E, 0x00, 0x00},  // c
    {0x01, 0x01, 0x0D, 0x13, 0x11, 0x11, 0x0F, 0x00, 0x00},  // d
    {0x00, 0x00, 0x0E, 0x11, 0x1F, 0x10, 0x0E, 0x00, 0x00},  // e
    {0x06, 0x09, 0x08, 0x1C, 0x08, 0x08, 0x08, 0x00, 0x00},  // f
    {0x00, 0x00, 0x0F, 0x11, 0x11, 0x13, 0x0D, 0x01, 0x0E},  // g
    {0x10, 0x10, 0x16, 0x19, 0x11, 0x11, 0x11, 0x00, 0x00},  // h
    {0x04, 0x00, 0x0C, 0x04, 0x04, 0x04, 0x0E, 0x00, 0x00},  // i
    {0x02, 0x00, 0x06, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C},  // j
    {0x10, 0x10, 0x12, 0x14, 0x18, 0x14, 0x12, 0x00, 0x00},  // k
    {0x0C, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E, 0x00, 0x00},  // l
    {0x00, 0x00, 0x1A, 0x15, 0x15, 0x15, 0x15, 0x00, 0x00},  // m
    {0x00, 0x00, 0x16, 0x19, 0x11, 0x11, 0x11, 0x00, 0x00},  // n
    {0x00, 0x00, 0x0E, 0x11, 0x11, 0x11, 0x0E, 0x00, 0x00},  // o
    {0x00, 0x00, 0x1E, 0x11, 0x11, 0x19, 0x16, 0x10, 0x10},  // p
    {0x00, 0x00, 0x0F, 0x11, 0x11, 0x13, 0x0D, 0x01, 0x01},  // q
    {0x00, 0x00, 0x16, 0x19, 0x10, 0x10, 0x10, 0x00, 0x00},  // r
    {0x00, 0x00, 0x0F, 0x10, 0x0E, 0x01, 0x1E, 0x00, 0x00},  // s
    {0x08, 0x08, 0x1C, 0x08, 0x08, 0x09, 0x06, 0x00, 0x00},  // t
    {0x00, 0x00, 0x11, 0x11, 0x11, 0x13, 0x0D, 0x00, 0x00},  // u
    {0x00, 0x00, 0x11, 0x11, 0x11, 0x0A, 0x04, 0x00, 0x00},  // v
    {0x00, 0x00, 0x11, 0x11, 0x15, 0x15, 0x0A, 0x00, 0x00},  // w
    {0x00, 0x00, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x00, 0x00},  // x
    {0x00, 0x00, 0x11, 0x11, 0x11, 0x13, 0x0D, 0x01, 0x0E},  // y
    {0x00, 0x00, 0x1F, 0x02, 0x04, 0x08, 0x1F, 0x00, 0x00},  // z
    {0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04, 0x00, 0x00},  // ? (unsupported)
    {0x04, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04},  // |
    {0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04, 0x00, 0x00},  // ? (unsupported)
    {0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04, 0x00, 0x00},  // ? (unsupported)
};

}  // namespace

int textWidth(const std::string& text, int scale) {
  if (text.empty()) return 0;
  return (static_cast<int>(text.size()) * kCellW - 1) * std::max(scale, 1);
}

void drawText(Image& image, int x, int y, const std::string& text, int scale, Rgb colour) {
  if (scale < 1) CARPUS_THROW_INPUT("text scale ", scale, " is invalid; expected an integer >= 1");
  int cx = x;
  for (char ch : text) {
    const int code = static_cast<unsigned char>(ch);
    const std::uint8_t* glyph = kFont[(code >= 32 && code <= 126) ? code - 32 : '?' - 32];
    for (int row = 0; row < kGlyphH; ++row)
      for (int col = 0; col < kGlyphW; ++col)
        if (glyph[row] & (1u << (kGlyphW - 1 - col)))
          for (int dy = 0; dy < scale; ++dy)
            for (int dx = 0; dx < scale; ++dx) image.set(cx + col * scale + dx, y + row * scale + dy, colour);
    cx += kCellW * scale;
  }
}

// ---------------------------------------------------------------------------------------------
// Validation, camera and layout

namespace {

void checkMesh(const Eigen::MatrixX3d& V, const Eigen::MatrixX3i& F, const std::string& what) {
  for (Eigen::Index i = 0; i < V.rows(); ++i)
    if (!V.row(i).allFinite())
      CARPUS_THROW_INPUT(what, " vertex ", i, " has a non-finite coordinate (", V(i, 0), ", ", V(i, 1), ", ",
                         V(i, 2), ")");
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int k = 0; k < 3; ++k)
      if (F(f, k) < 0 || F(f, k) >= V.rows())
        CARPUS_THROW_INPUT(what, " face ", f, " has vertex index ", F(f, k), " (corner ", k,
                           "); expected an index in [0, ", V.rows(), ")");
}

void checkOptions(const RenderOptions& o) {
  if (o.width < 16 || o.width > 8192 || o.height < 16 || o.height > 8192)
    CARPUS_THROW_INPUT("image size ", o.width, " x ", o.height, " is invalid; width and height must be in [16, 8192]");
  checkRange(o.lo, o.hi);
  if (!o.viewDirection.allFinite() || o.viewDirection.norm() < 1e-12)
    CARPUS_THROW_INPUT("viewDirection (", o.viewDirection.transpose(), ") is invalid; expected a finite non-zero vector");
  if (!o.up.allFinite() || o.up.norm() < 1e-12)
    CARPUS_THROW_INPUT("up (", o.up.transpose(), ") is invalid; expected a finite non-zero vector");
  if (o.viewDirection.normalized().cross(o.up.normalized()).norm() < 1e-6)
    CARPUS_THROW_INPUT("up (", o.up.transpose(), ") is parallel to viewDirection (", o.viewDirection.transpose(),
                       "); expected a direction that is not");
  if (!(o.margin >= 0 && o.margin <= 0.45))
    CARPUS_THROW_INPUT("margin ", o.margin, " is invalid; expected a fraction in [0, 0.45]");
  if (o.supersample < 1 || o.supersample > 4)
    CARPUS_THROW_INPUT("supersample ", o.supersample, " is invalid; expected 1, 2, 3 or 4");
  if (!(o.ambient >= 0 && o.ambient <= 1)) CARPUS_THROW_INPUT("ambient ", o.ambient, " is invalid; expected [0, 1]");
  if (!(o.isoLineWidth > 0 && o.isoLineWidth <= 16))
    CARPUS_THROW_INPUT("isoLineWidth ", o.isoLineWidth, " px is invalid; expected (0, 16]");
  for (std::size_t i = 0; i < o.isoValues.size(); ++i)
    if (!std::isfinite(o.isoValues[i])) CARPUS_THROW_INPUT("isoValues[", i, "] = ", o.isoValues[i], " is not finite");
  if (o.textScale < 0 || o.textScale > 64)
    CARPUS_THROW_INPUT("textScale ", o.textScale, " is invalid; expected 0 (automatic) or 1..64");
}

void checkInput(const Eigen::MatrixX3d& V, const Eigen::MatrixX3i& F, const Eigen::VectorXd& values,
                const RenderOptions& options, const std::vector<ContextMesh>& context) {
  checkOptions(options);
  if (values.size() != V.rows())
    CARPUS_THROW_INPUT("values has ", values.size(), " entries; expected one per vertex of V (", V.rows(), ")");
  checkMesh(V, F, "mesh");
  for (std::size_t c = 0; c < context.size(); ++c)
    checkMesh(context[c].vertices, context[c].faces, "context mesh " + std::to_string(c));
}

// Tick values of the legend: multiples of a 'nice' step (1, 2, 2.5 or 5 times a power of ten) in
// [lo, hi], at most maxTicks of them, and the number of decimals that shows the step exactly.
struct Ticks {
  std::vector<double> values;
  int decimals = 1;
};

Ticks legendTicks(double lo, double hi, int maxTicks) {
  maxTicks = std::max(maxTicks, 2);
  const double range = hi - lo;
  double step = 0;
  const double base = std::pow(10.0, std::floor(std::log10(range / maxTicks)) - 1);
  for (double decade = base; step == 0; decade *= 10)
    for (double m : {1.0, 2.0, 2.5, 5.0}) {
      const double s = m * decade;
      const double count = std::floor(hi / s + 1e-9) - std::ceil(lo / s - 1e-9) + 1;
      if (count <= maxTicks) {
        step = s;
        break;
      }
    }
  Ticks t;
  for (double k = std::ceil(lo / step - 1e-9); k * step <= hi + 1e-9 * step; k += 1) {
    const double v = k * step;
    t.values.push_back(std::abs(v) < 1e-9 * step ? 0.0 : v);
  }
  t.decimals = step >= 10 ? 0 : 1;
  while (t.decimals < 6) {
    const double scaled = step * std::pow(10.0, t.decimals);
    if (std::abs(scaled - std::round(scaled)) < 1e-6 * scaled) break;
    ++t.decimals;
  }
  return t;
}

std::string formatTick(double v, int decimals) {
  char buffer[64];
  std::snprintf(buffer, sizeof buffer, "%.*f", decimals, v);
  return buffer;
}

// The complete layout, with what the legend needs to draw itself.
struct FullLayout {
  RenderLayout layout;
  int titleScale = 1;
  int tickLength = 0, labelGap = 0, pad = 0;
  Ticks ticks;
  std::vector<std::string> tickLabels;
  bool noDataSwatch = false;
};

ViewProjection fitView(const std::vector<const Eigen::MatrixX3d*>& meshes, const RenderOptions& o, const PixelRect& plot) {
  ViewProjection view;
  view.forward = o.viewDirection.normalized();
  view.right = view.forward.cross(o.up).normalized();
  view.up = view.right.cross(view.forward).normalized();
  Eigen::Vector2d lower = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector2d upper = -lower;
  for (const Eigen::MatrixX3d* V : meshes)
    for (Eigen::Index i = 0; i < V->rows(); ++i) {
      const Eigen::Vector3d p = V->row(i).transpose();
      const Eigen::Vector2d q(p.dot(view.right), p.dot(view.up));
      lower = lower.cwiseMin(q);
      upper = upper.cwiseMax(q);
    }
  const Eigen::Vector2d plotCentre(plot.x + 0.5 * plot.width, plot.y + 0.5 * plot.height);
  if (!(lower.x() <= upper.x())) {  // nothing to draw
    view.pixelsPerMm = 1;
    view.origin = plotCentre;
    return view;
  }
  const Eigen::Vector2d extent = upper - lower;
  const double usableW = plot.width * (1 - 2 * o.margin), usableH = plot.height * (1 - 2 * o.margin);
  double ppm = std::numeric_limits<double>::infinity();
  if (extent.x() > 0) ppm = std::min(ppm, usableW / extent.x());
  if (extent.y() > 0) ppm = std::min(ppm, usableH / extent.y());
  if (!std::isfinite(ppm) || ppm <= 0) ppm = 1;  // a single point
  const Eigen::Vector2d centre = 0.5 * (lower + upper);
  view.pixelsPerMm = ppm;
  view.origin = plotCentre - ppm * Eigen::Vector2d(centre.x(), -centre.y());
  return view;
}

FullLayout computeLayout(const Eigen::MatrixX3d& V, const Eigen::VectorXd& values, const RenderOptions& o,
                         const std::vector<ContextMesh>& context) {
  FullLayout L;
  const int s = o.textScale > 0 ? o.textScale : std::max(1, (o.height + 200) / 400);
  L.layout.textScale = s;
  L.titleScale = s + 1;
  L.pad = 4 * s;
  L.tickLength = 3 * s;
  L.labelGap = 2 * s;

  int top = 0;
  if (!o.title.empty()) {
    const int band = kCellH * L.titleScale + 2 * L.pad;
    if (band <= o.height / 3) {
      L.layout.titleBand = {0, 0, o.width, band};
      top = band;
    }
  }
  PixelRect plot{0, top, o.width, o.height - top};
  if (o.legend) {
    const int available = o.height - top;
    const int barH = static_cast<int>(std::lround(0.6 * available));
    const int barW = 10 * s;
    L.ticks = legendTicks(o.lo, o.hi, std::min(8, barH / (2 * kCellH * s)));
    int labelW = 0;
    for (double v : L.ticks.values) {
      L.tickLabels.push_back(formatTick(v, L.ticks.decimals));
      labelW = std::max(labelW, textWidth(L.tickLabels.back(), s));
    }
    for (Eigen::Index i = 0; i < values.size(); ++i)
      if (std::isnan(values[i])) {
        L.noDataSwatch = true;
        break;
      }
    int content = std::max(barW + L.tickLength + L.labelGap + labelW, textWidth(o.legendLabel, s));
    if (L.noDataSwatch) content = std::max(content, barW + L.labelGap + textWidth("no data", s));
    const int panel = content + 2 * L.pad;
    if (panel <= o.width / 2 && barH >= 8) {
      L.layout.colorBar = {o.width - panel + L.pad, top + (available - barH) / 2, barW, barH};
      plot.width = o.width - panel;
    } else {
      L.tickLabels.clear();
      L.ticks.values.clear();
      L.noDataSwatch = false;
    }
  }
  L.layout.plot = plot;
  std::vector<const Eigen::MatrixX3d*> meshes{&V};
  for (const ContextMesh& c : context) meshes.push_back(&c.vertices);
  L.layout.view = fitView(meshes, o, plot);
  return L;
}

// ---------------------------------------------------------------------------------------------
// Rasterizer

// An edge function evaluated in a canonical direction (lexicographically smaller end point first),
// so that the two triangles sharing an edge compute exactly opposite values: a sample on the edge is
// then owned by exactly one of them (top-left rule).
struct Edge {
  double px, py;  // canonical start point
  double dx, dy;  // canonical direction times the sign (+1 when the triangle's edge runs that way); exact
  bool topLeft;   // in the triangle's direction (interior on the positive side)

  Edge(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
    const bool forward = a.x() < b.x() || (a.x() == b.x() && a.y() < b.y());
    const Eigen::Vector2d& p = forward ? a : b;
    const Eigen::Vector2d& q = forward ? b : a;
    px = p.x();
    py = p.y();
    const double sign = forward ? 1.0 : -1.0;
    dx = sign * (q.x() - p.x());
    dy = sign * (q.y() - p.y());
    const double tdx = b.x() - a.x(), tdy = b.y() - a.y();
    // Image y points down; interior on the positive side: a top edge is horizontal with the interior
    // below (dx > 0), a left edge goes up the screen (dy < 0).
    topLeft = (tdy == 0 && tdx > 0) || tdy < 0;
    if (dy != 0) dxOverDy = dx / dy;
  }
  double operator()(double x, double y) const { return dx * (y - py) - dy * (x - px); }
  double rowTerm(double y) const { return dx * (y - py); }  // E(x, y) = rowTerm(y) - dy * (x - px), same rounding
  double crossingX(double y) const { return px + dxOverDy * (y - py); }  // about where E(., y) = 0 (dy != 0)
  double dxOverDy = 0;
  bool inside(double e) const { return e > 0 || (e == 0 && topLeft); }
};

// A triangle ready for shading: affine functions of the sample position (supersampled pixels).
struct ShadedTriangle {
  double ax, ay;          // reference point (corner a)
  double v0, vx, vy;      // value (main mesh only)
  double i0, ix, iy;      // Lambert intensity
  double pixelsPerValue;  // 1 / |grad value| in image pixels, for iso-lines
  int mesh;               // 0 = main mesh, k = context mesh k - 1
};

struct Plane {
  double f0, fx, fy;
};
Plane planeOf(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& c, double fa, double fb,
              double fc, double twiceArea) {
  const double ux = b.x() - a.x(), uy = b.y() - a.y(), wx = c.x() - a.x(), wy = c.y() - a.y();
  const double gx = ((fb - fa) * wy - (fc - fa) * uy) / twiceArea;
  const double gy = ((fc - fa) * ux - (fb - fa) * wx) / twiceArea;
  return {fa, gx, gy};
}

// Shade of a surface whose normal makes cosine = |n . light| with the light: ambient at 0, exactly 1 at 1.
double lambert(double cosine, double ambient) { return 1 - (1 - ambient) * (1 - std::min(cosine, 1.0)); }

// Per-vertex Lambert intensities (headlight along -forward, two-sided).
Eigen::VectorXd vertexIntensity(const Eigen::MatrixX3d& V, const Eigen::MatrixX3i& F, const RenderOptions& o,
                                const Eigen::Vector3d& forward) {
  Eigen::VectorXd intensity = Eigen::VectorXd::Ones(V.rows());
  if (!o.lighting || !o.smoothNormals) return intensity;
  Eigen::MatrixX3d N = Eigen::MatrixX3d::Zero(V.rows(), 3);
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    const Eigen::Vector3d a = V.row(F(f, 0)), b = V.row(F(f, 1)), c = V.row(F(f, 2));
    const Eigen::RowVector3d n = (b - a).cross(c - a).transpose();  // length = 2 * area
    for (int k = 0; k < 3; ++k) N.row(F(f, k)) += n;
  }
  for (Eigen::Index i = 0; i < V.rows(); ++i) {
    const double len = N.row(i).norm();
    if (len > 0) intensity[i] = lambert(std::abs(N.row(i).dot(forward.transpose()) / len), o.ambient);
  }
  return intensity;
}

// The meshes' triangles set up in sample space, then drawn band by band: each band of image rows
// has its own small depth buffer, so the buffers stay in cache and the bands run in parallel
// (the picture does not depend on the number of threads).
class Rasterizer {
 public:
  Rasterizer(const PixelRect& plot, int s, const ViewProjection& view)
      : plot_(plot), s_(s), view_(view), width_(plot.width * s), height_(plot.height * s) {}

  // Sample-space position of a world point.
  Eigen::Vector2d sample(const Eigen::Vector3d& p) const {
    const Eigen::Vector2d q = view_.toPixel(p);
    return {(q.x() - plot_.x) * s_, (q.y() - plot_.y) * s_};
  }

  void addMesh(const Eigen::MatrixX3d& V, const Eigen::MatrixX3i& F, const Eigen::VectorXd* values, int mesh,
               const RenderOptions& o) {
    std::vector<Eigen::Vector2d> P(static_cast<std::size_t>(V.rows()));
    std::vector<double> Z(static_cast<std::size_t>(V.rows()));
    for (Eigen::Index i = 0; i < V.rows(); ++i) {
      const Eigen::Vector3d p = V.row(i).transpose();
      P[static_cast<std::size_t>(i)] = sample(p);
      Z[static_cast<std::size_t>(i)] = view_.depth(p);
    }
    const Eigen::VectorXd I = vertexIntensity(V, F, o, view_.forward);
    shading_.reserve(shading_.size() + static_cast<std::size_t>(F.rows()));
    coverage_.reserve(coverage_.size() + static_cast<std::size_t>(F.rows()));
    const auto at = [](const auto& array, int i) { return array[static_cast<std::size_t>(i)]; };
    for (Eigen::Index f = 0; f < F.rows(); ++f) {
      std::array<int, 3> v{F(f, 0), F(f, 1), F(f, 2)};
      if (o.cullBackFaces) {
        const Eigen::Vector3d A = V.row(v[0]), B = V.row(v[1]), C = V.row(v[2]);
        if ((B - A).cross(C - A).dot(view_.forward) > 0) continue;  // outward normal points away from the camera
      }
      double twiceArea = Edge(at(P, v[0]), at(P, v[1]))(at(P, v[2]).x(), at(P, v[2]).y());
      if (!(std::abs(twiceArea) > 0)) continue;  // degenerate in the picture
      if (twiceArea < 0) {
        std::swap(v[1], v[2]);
        twiceArea = -twiceArea;
      }
      const Eigen::Vector2d &a = at(P, v[0]), &b = at(P, v[1]), &c = at(P, v[2]);
      // Samples (x + 0.5, y + 0.5) inside the bounding box.
      Coverage r{a, b, c, planeOf(a, b, c, at(Z, v[0]), at(Z, v[1]), at(Z, v[2]), twiceArea), 0, 0, 0, 0};
      r.x0 = std::max(0, static_cast<int>(std::ceil(std::min({a.x(), b.x(), c.x()}) - 0.5)));
      r.x1 = std::min(width_ - 1, static_cast<int>(std::floor(std::max({a.x(), b.x(), c.x()}) - 0.5)));
      r.y0 = std::max(0, static_cast<int>(std::ceil(std::min({a.y(), b.y(), c.y()}) - 0.5)));
      r.y1 = std::min(height_ - 1, static_cast<int>(std::floor(std::max({a.y(), b.y(), c.y()}) - 0.5)));
      if (r.x0 > r.x1 || r.y0 > r.y1) continue;  // covers no sample

      ShadedTriangle t{};
      t.ax = a.x();
      t.ay = a.y();
      t.mesh = mesh;
      if (values) {
        const Plane pv = planeOf(a, b, c, (*values)[v[0]], (*values)[v[1]], (*values)[v[2]], twiceArea);
        t.v0 = pv.f0;
        t.vx = pv.fx;
        t.vy = pv.fy;
        t.pixelsPerValue = 1 / (std::hypot(pv.fx, pv.fy) * s_);  // inf for a constant value: no line unless on it
      }
      if (o.lighting && !o.smoothNormals) {
        const Eigen::Vector3d A = V.row(v[0]), B = V.row(v[1]), C = V.row(v[2]);
        const Eigen::Vector3d n = (B - A).cross(C - A);
        t.i0 = n.norm() > 0 ? lambert(std::abs(n.normalized().dot(view_.forward)), o.ambient) : 1.0;
      } else {
        const Plane pi = planeOf(a, b, c, I[v[0]], I[v[1]], I[v[2]], twiceArea);
        t.i0 = pi.f0;
        t.ix = pi.fx;
        t.iy = pi.fy;
      }
      shading_.push_back(t);
      coverage_.push_back(r);
    }
  }

  // Draws every triangle into `image` (inside the plot rectangle): z-buffer per sample, deferred
  // shading, box filter over the s x s samples of a pixel.
  void draw(Image& image, const RenderOptions& o, const std::vector<ContextMesh>& context) const {
    const int bandRows = kBandPixels * s_;  // sample rows per band
    const int nBands = (height_ + bandRows - 1) / bandRows;
    std::vector<std::vector<int>> bins(static_cast<std::size_t>(std::max(nBands, 0)));
    for (std::size_t t = 0; t < coverage_.size(); ++t)
      for (int band = coverage_[t].y0 / bandRows; band <= coverage_[t].y1 / bandRows; ++band)
        bins[static_cast<std::size_t>(band)].push_back(static_cast<int>(t));
    std::vector<Colour> contextColours;
    for (const ContextMesh& c : context) contextColours.push_back(toColour(c.colour));

    struct Buffers {
      std::vector<double> depth;
      std::vector<int> id;
    };
    tbb::enumerable_thread_specific<Buffers> buffers;  // one band's depth and id buffers per thread
    tbb::parallel_for(0, nBands, [&](int band) {
      const int sy0 = band * bandRows, sy1 = std::min(height_, sy0 + bandRows);  // sample rows [sy0, sy1)
      const std::size_t n = static_cast<std::size_t>(width_) * static_cast<std::size_t>(sy1 - sy0);
      Buffers& b = buffers.local();
      b.depth.assign(n, std::numeric_limits<double>::infinity());
      b.id.assign(n, -1);
      for (int t : bins[static_cast<std::size_t>(band)]) rasterize(coverage_[static_cast<std::size_t>(t)], t, sy0, sy1, b.depth, b.id);
      shadeBand(image, o, contextColours, sy0, sy1, b.id);
    });
  }

 private:
  static constexpr int kBandPixels = 16;  // image rows per band

  struct Coverage {
    Eigen::Vector2d a, b, c;  // sample-space corners, counter-clockwise in the picture (positive edge functions)
    Plane z;                  // depth
    int x0, x1, y0, y1;       // sample bounding box, inclusive, clipped to the plot
  };

  void rasterize(const Coverage& r, int t, int sy0, int sy1, std::vector<double>& depth, std::vector<int>& id) const {
    const Edge e[3] = {Edge(r.b, r.c), Edge(r.c, r.a), Edge(r.a, r.b)};
    const double ax = r.a.x(), ay = r.a.y(), z0 = r.z.f0, zx = r.z.fx, zy = r.z.fy;
    const int y0 = std::max(r.y0, sy0), y1 = std::min(r.y1, sy1 - 1);
    double* const depthData = depth.data();
    int* const idData = id.data();
    for (int y = y0; y <= y1; ++y) {
      const double py = y + 0.5;
      const double row0 = e[0].rowTerm(py), row1 = e[1].rowTerm(py), row2 = e[2].rowTerm(py);
      // The row's span where every edge function is about >= 0, one sample wider on each side;
      // the exact test below decides.
      double lo = r.x0, hi = r.x1;
      for (const Edge& edge : e) {
        if (edge.dy == 0) continue;
        const double crossing = edge.crossingX(py) - 0.5;  // sample index where E = 0
        if (edge.dy < 0) lo = std::max(lo, crossing - 1);  // E grows with x
        else hi = std::min(hi, crossing + 1);
      }
      if (!(lo <= hi)) continue;
      // ceil(lo) and floor(hi) of values in [x0, x1] (non-negative)
      int xa = static_cast<int>(lo), xb = static_cast<int>(hi);
      if (xa < lo) ++xa;
      // Along a row each edge function, as computed, is monotone in x (every rounding step is), so
      // the samples that pass the exact test form one run: find its ends, then fill it.
      const auto inside = [&](int x) {
        const double px = x + 0.5;
        return e[0].inside(row0 - e[0].dy * (px - e[0].px)) && e[1].inside(row1 - e[1].dy * (px - e[1].px)) &&
               e[2].inside(row2 - e[2].dy * (px - e[2].px));
      };
      while (xa <= xb && !inside(xa)) ++xa;
      while (xb > xa && !inside(xb)) --xb;
      const std::size_t row = static_cast<std::size_t>(y - sy0) * static_cast<std::size_t>(width_);
      const double zRow = z0 + zy * (py - ay);
      for (int x = xa; x <= xb; ++x) {
        const double z = zRow + zx * (x + 0.5 - ax);
        const std::size_t k = row + static_cast<std::size_t>(x);
        if (z < depthData[k]) {  // the first of equally near triangles stays
          depthData[k] = z;
          idData[k] = t;
        }
      }
    }
  }

  // Colour of triangle t shaded at sample-space point (sx, sy): the value's colour (or the context
  // grey) times the Lambert shade, blended with the iso colour by the iso-lines' pixel coverage.
  Colour shadeAt(const ShadedTriangle& tri, double sx, double sy, const RenderOptions& o,
                 const std::vector<Colour>& contextColours) const {
    const double dx = sx - tri.ax, dy = sy - tri.ay;
    const double shade = clamp01(tri.i0 + tri.ix * dx + tri.iy * dy);
    if (tri.mesh != 0) {
      const Colour& base = contextColours[static_cast<std::size_t>(tri.mesh - 1)];
      return {base.r * shade, base.g * shade, base.b * shade};
    }
    const double v = tri.v0 + tri.vx * dx + tri.vy * dy;
    const Colour base = colourOf(v, o.lo, o.hi, o.map);
    Colour c{base.r * shade, base.g * shade, base.b * shade};
    if (!o.isoValues.empty()) {
      // Distance to the iso-line in image pixels (the value is linear across the triangle), and the
      // fraction of a pixel-wide box filter the line of width isoLineWidth covers.
      double coverage = 0;
      for (double iso : o.isoValues)
        coverage = std::max(coverage, clamp01(0.5 * o.isoLineWidth + 0.5 - std::abs(v - iso) * tri.pixelsPerValue));
      if (coverage > 0) {
        const Colour line = toColour(o.isoColour);
        c = {c.r + coverage * (line.r - c.r), c.g + coverage * (line.g - c.g), c.b + coverage * (line.b - c.b)};
      }
    }
    return c;
  }

  // Pixels of the sample rows [sy0, sy1): multisample anti-aliasing. Each triangle seen by some of
  // a pixel's s x s samples is shaded once, at the pixel centre, and weighted by its share of them.
  void shadeBand(Image& image, const RenderOptions& o, const std::vector<Colour>& contextColours, int sy0, int sy1,
                 const std::vector<int>& id) const {
    const int s = s_;
    const int n = s * s;
    const Colour background = toColour(o.background);
    std::array<int, 16> ids{};
    std::array<const int*, 4> sampleRows{};
    for (int y = sy0 / s; y < sy1 / s; ++y) {
      for (int j = 0; j < s; ++j)
        sampleRows[static_cast<std::size_t>(j)] = id.data() + static_cast<std::size_t>(y * s + j - sy0) * static_cast<std::size_t>(width_);
      std::uint8_t* out = image.rgb.data() + (static_cast<std::size_t>(plot_.y + y) * static_cast<std::size_t>(image.width) +
                                              static_cast<std::size_t>(plot_.x)) * 3;
      for (int x = 0; x < plot_.width; ++x, out += 3) {
        const int first = sampleRows[0][x * s];
        bool uniform = true;
        for (int j = 0; j < s; ++j)
          for (int i = 0; i < s; ++i) {
            const int t = sampleRows[static_cast<std::size_t>(j)][x * s + i];
            ids[static_cast<std::size_t>(j * s + i)] = t;
            uniform &= t == first;
          }
        if (uniform && first < 0) continue;  // background, already there
        const double cx = (x + 0.5) * s, cy = (y + 0.5) * s;  // pixel centre in samples
        const auto colourOfId = [&](int t) {
          return t < 0 ? background : shadeAt(shading_[static_cast<std::size_t>(t)], cx, cy, o, contextColours);
        };
        Colour c;
        if (uniform) {
          c = colourOfId(first);
        } else {
          c = {0, 0, 0};
          for (int k = 0; k < n; ++k) {
            const int t = ids[static_cast<std::size_t>(k)];
            if (std::find(ids.begin(), ids.begin() + k, t) != ids.begin() + k) continue;  // done already
            const double weight = double(std::count(ids.begin() + k, ids.begin() + n, t)) / n;
            const Colour ct = colourOfId(t);
            c = {c.r + weight * ct.r, c.g + weight * ct.g, c.b + weight * ct.b};
          }
        }
        const Rgb rgb = toRgb(c);
        out[0] = rgb.r;
        out[1] = rgb.g;
        out[2] = rgb.b;
      }
    }
  }

  PixelRect plot_;
  int s_;
  ViewProjection view_;
  int width_, height_;  // in samples
  std::vector<ShadedTriangle> shading_;
  std::vector<Coverage> coverage_;
};

void fillRect(Image& image, const PixelRect& r, Rgb colour) {
  for (int y = r.y; y < r.y + r.height; ++y)
    for (int x = r.x; x < r.x + r.width; ++x) image.set(x, y, colour);
}

void drawLegend(Image& image, const FullLayout& L, const RenderOptions& o) {
  const PixelRect& bar = L.layout.colorBar;
  if (bar.empty()) return;
  const int s = L.layout.textScale;
  const double range = o.hi - o.lo;
  for (int j = 0; j < bar.height; ++j) {
    const double v = o.hi - (j + 0.5) / bar.height * range;
    for (int i = 0; i < bar.width; ++i) image.set(bar.x + i, bar.y + j, toRgb(colourOf(v, o.lo, o.hi, o.map)));
  }
  // Iso values as lines across the bar.
  for (double iso : o.isoValues) {
    if (iso < o.lo || iso > o.hi) continue;
    const int y = bar.y + std::min(bar.height - 1, static_cast<int>(std::floor((o.hi - iso) / range * bar.height)));
    for (int i = 0; i < bar.width; ++i) image.set(bar.x + i, y, o.isoColour);
  }
  // Frame just outside the bar.
  const Rgb frame = o.textColour;
  for (int i = -1; i <= bar.width; ++i) {
    image.set(bar.x + i, bar.y - 1, frame);
    image.set(bar.x + i, bar.y + bar.height, frame);
  }
  for (int j = -1; j <= bar.height; ++j) {
    image.set(bar.x - 1, bar.y + j, frame);
    image.set(bar.x + bar.width, bar.y + j, frame);
  }
  // Ticks and their labels, vertically centred on the tick.
  for (std::size_t k = 0; k < L.ticks.values.size(); ++k) {
    const double v = L.ticks.values[k];
    const int y = bar.y + std::min(bar.height - 1, static_cast<int>(std::floor((o.hi - v) / range * bar.height)));
    for (int t = 0; t < L.tickLength; ++t)
      for (int w = 0; w < std::max(1, s / 2); ++w) image.set(bar.x + bar.width + 1 + t, y + w, frame);
    drawText(image, bar.x + bar.width + 1 + L.tickLength + L.labelGap, y - (kCapH * s) / 2, L.tickLabels[k], s,
             o.textColour);
  }
  // Label above, and the no-data swatch below.
  drawText(image, bar.x, bar.y - L.pad - kCellH * s, o.legendLabel, s, o.textColour);
  if (L.noDataSwatch) {
    const PixelRect swatch{bar.x, bar.y + bar.height + 2 * L.pad, bar.width, kCapH * s};
    fillRect(image, swatch, kNoDataColour);
    drawText(image, swatch.x + swatch.width + L.labelGap, swatch.y, "no data", s, o.textColour);
  }
}

}  // namespace

Eigen::Vector2d ViewProjection::toPixel(const Eigen::Vector3d& p) const {
  return origin + pixelsPerMm * Eigen::Vector2d(p.dot(right), -p.dot(up));
}

RenderLayout renderLayout(const Eigen::MatrixX3d& V, const Eigen::MatrixX3i& F, const Eigen::VectorXd& values,
                          const RenderOptions& options, const std::vector<ContextMesh>& context) {
  checkInput(V, F, values, options, context);
  return computeLayout(V, values, options, context).layout;
}

Image renderDistanceMap(const Eigen::MatrixX3d& V, const Eigen::MatrixX3i& F, const Eigen::VectorXd& values,
                        const RenderOptions& o, const std::vector<ContextMesh>& context) {
  checkInput(V, F, values, o, context);
  const FullLayout L = computeLayout(V, values, o, context);
  const PixelRect& plot = L.layout.plot;
  const int s = o.supersample;

  Rasterizer raster(plot, s, L.layout.view);
  raster.addMesh(V, F, &values, 0, o);
  for (std::size_t c = 0; c < context.size(); ++c)
    raster.addMesh(context[c].vertices, context[c].faces, nullptr, static_cast<int>(c) + 1, o);

  Image image = Image::filled(o.width, o.height, o.background);
  raster.draw(image, o, context);

  if (!L.layout.titleBand.empty()) {
    const PixelRect& band = L.layout.titleBand;
    const int w = textWidth(o.title, L.titleScale);
    drawText(image, band.x + (band.width - w) / 2, band.y + L.pad, o.title, L.titleScale, o.textColour);
  }
  drawLegend(image, L, o);
  return image;
}

// ---------------------------------------------------------------------------------------------
// PNG

namespace {
void appendToString(void* context, void* data, int size) {
  static_cast<std::string*>(context)->append(static_cast<const char*>(data), static_cast<std::size_t>(size));
}
}  // namespace

void writePng(const std::string& path, const Image& image) {
  if (image.width <= 0 || image.height <= 0 ||
      image.rgb.size() != static_cast<std::size_t>(image.width) * static_cast<std::size_t>(image.height) * 3)
    CARPUS_THROW_INPUT(path, ": cannot write a PNG of a malformed image (", image.width, " x ", image.height, " with ",
                       image.rgb.size(), " bytes; expected width * height * 3 > 0)");
  std::string png;
  if (!stbi_write_png_to_func(appendToString, &png, image.width, image.height, 3, image.rgb.data(), image.width * 3))
    CARPUS_THROW_INPUT(path, ": PNG encoding failed");
  writeFileAtomically(path, [&](std::ostream& out) { out.write(png.data(), static_cast<std::streamsize>(png.size())); });
}

}  // namespace carpus::analysis
