// Distance pictures (analysis/render.h): colour maps, what lands on which pixel (constant and linear
// values, depth order, orientation, iso-lines, no cracks between triangles), the legend's colours,
// the bitmap font, the PNG round trip through stb_image, and bad input naming what is wrong.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>
#include <functional>
#include <limits>

#include "carpus/analysis/render.h"
#include "carpus/surface/error.h"

#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-function"
#endif
#define STB_IMAGE_STATIC
#define STB_IMAGE_IMPLEMENTATION
#include <stb/stb_image.h>
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif

using namespace carpus;
using namespace carpus::analysis;
using ::testing::HasSubstr;

namespace {

const double kNaN = std::numeric_limits<double>::quiet_NaN();

// Largest channel difference.
int colourDistance(Rgb a, Rgb b) {
  return std::max({std::abs(a.r - b.r), std::abs(a.g - b.g), std::abs(a.b - b.b)});
}

// Pixel containing world point p.
Rgb pixelAt(const Image& im, const RenderLayout& layout, const Eigen::Vector3d& p) {
  const Eigen::Vector2d q = layout.view.toPixel(p);
  return im.at(static_cast<int>(std::floor(q.x())), static_cast<int>(std::floor(q.y())));
}

// World point (on the plane z = 0, view along -z) at the centre of pixel (x, y).
Eigen::Vector3d worldAtPixelCentre(const RenderLayout& layout, int x, int y) {
  const ViewProjection& v = layout.view;
  const Eigen::Vector2d d = (Eigen::Vector2d(x + 0.5, y + 0.5) - v.origin) / v.pixelsPerMm;
  return d.x() * v.right - d.y() * v.up;
}

// The unit square [0, 1]^2 at height z as two triangles (both orientations present).
void square(double z, Eigen::MatrixX3d& V, Eigen::MatrixX3i& F) {
  V.resize(4, 3);
  V << 0, 0, z, 1, 0, z, 1, 1, z, 0, 1, z;
  F.resize(2, 3);
  F << 0, 1, 2, 0, 3, 2;
}

RenderOptions plainOptions() {
  RenderOptions o;
  o.width = 200;
  o.height = 160;
  o.legend = false;
  o.lighting = false;
  return o;
}

std::string inputError(const std::function<void()>& f) {
  try {
    f();
  } catch (const InvalidInput& e) {
    return e.what();
  }
  return "(no InvalidInput thrown)";
}

}  // namespace

TEST(Colorize, ClampsOutsideTheRangeAndGreysNaN) {
  for (ColorMap map : {ColorMap::Sequential, ColorMap::Diverging}) {
    EXPECT_EQ(colorize(-5, 0, 3, map), colorize(0, 0, 3, map));
    EXPECT_EQ(colorize(7, 0, 3, map), colorize(3, 0, 3, map));
    EXPECT_EQ(colorize(kNaN, 0, 3, map), kNoDataColour);
    EXPECT_NE(colorize(0, 0, 3, map), colorize(3, 0, 3, map));
  }
  // Diverging: the RdBu ends and white-ish (247) at the midpoint.
  EXPECT_EQ(colorize(-2, -2, 2, ColorMap::Diverging), (Rgb{0x67, 0x00, 0x1f}));
  EXPECT_EQ(colorize(0, -2, 2, ColorMap::Diverging), (Rgb{247, 247, 247}));
  EXPECT_EQ(colorize(2, -2, 2, ColorMap::Diverging), (Rgb{0x05, 0x30, 0x61}));
  // Sequential: red at lo (contact), blue at hi (far).
  const Rgb contact = colorize(0, 0, 3, ColorMap::Sequential), far = colorize(3, 0, 3, ColorMap::Sequential);
  EXPECT_GT(contact.r, 2 * contact.g);
  EXPECT_GT(contact.r, 2 * contact.b);
  EXPECT_GT(far.b, 2 * far.r);
  EXPECT_GT(far.b, far.g);
  // Continuous: neighbouring values give neighbouring colours.
  for (double v = 0; v < 3; v += 0.01) {
    EXPECT_LE(colourDistance(colorize(v, 0, 3, ColorMap::Sequential), colorize(v + 0.01, 0, 3, ColorMap::Sequential)), 6) << v;
    EXPECT_LE(colourDistance(colorize(v, 0, 3, ColorMap::Diverging), colorize(v + 0.01, 0, 3, ColorMap::Diverging)), 6) << v;
  }
  EXPECT_THAT(inputError([] { colorize(1, 2, 2, ColorMap::Sequential); }), HasSubstr("colour-map range [2, 2]"));
  EXPECT_THAT(inputError([] { colorize(1, kNaN, 2, ColorMap::Sequential); }), HasSubstr("expected finite lo < hi"));
}

TEST(Render, ConstantTriangleShowsItsColourInsideAndBackgroundOutside) {
  Eigen::MatrixX3d V(3, 3);
  V << -1, -1, 0, 1, -1, 0, 0, 1, 0;
  Eigen::MatrixX3i F(1, 3);
  F << 0, 1, 2;
  const Eigen::VectorXd values = Eigen::VectorXd::Constant(3, 1.5);
  RenderOptions o = plainOptions();
  o.lighting = true;  // facing the camera: full brightness
  const RenderLayout layout = renderLayout(V, F, values, o);
  const Image im = renderDistanceMap(V, F, values, o);
  ASSERT_EQ(im.width, 200);
  ASSERT_EQ(im.height, 160);
  ASSERT_EQ(im.rgb.size(), 200u * 160u * 3u);
  EXPECT_EQ(pixelAt(im, layout, {0, -1.0 / 3, 0}), colorize(1.5, o.lo, o.hi, o.map));
  EXPECT_EQ(im.at(2, 2), o.background);
  EXPECT_EQ(im.at(199, 0), o.background);
  EXPECT_EQ(pixelAt(im, layout, {0.9, 0.9, 0}), o.background);  // beside the apex

  // Fitted: the 2 x 2 mm triangle fills the 160 px height less 5 % margins.
  EXPECT_NEAR(layout.view.pixelsPerMm, 160 * 0.9 / 2, 1e-12);
  EXPECT_NEAR(layout.view.toPixel({0, 0, 0}).x(), 100, 1e-9);
  EXPECT_NEAR(layout.view.toPixel({0, 0, 0}).y(), 80, 1e-9);
}

TEST(Render, LinearValuesGiveTheColourOfTheInterpolatedValue) {
  Eigen::MatrixX3d V;
  Eigen::MatrixX3i F;
  square(0, V, F);
  const Eigen::VectorXd values = 3 * V.col(0);  // 0 at x = 0, 3 at x = 1
  const RenderOptions o = plainOptions();
  const RenderLayout layout = renderLayout(V, F, values, o);
  const Image im = renderDistanceMap(V, F, values, o);
  for (double fraction : {0.25, 0.75}) {
    const Eigen::Vector2d q = layout.view.toPixel({fraction, 0.5, 0});
    const int x = static_cast<int>(std::floor(q.x())), y = static_cast<int>(std::floor(q.y()));
    const double value = 3 * worldAtPixelCentre(layout, x, y).x();
    EXPECT_NEAR(value, 3 * fraction, 3.0 / layout.view.pixelsPerMm);
    EXPECT_LE(colourDistance(im.at(x, y), colorize(value, 0, 3, o.map)), 1) << fraction;
    EXPECT_LE(colourDistance(im.at(x, y), colorize(3 * fraction, 0, 3, o.map)), 4) << fraction;
  }
  // Lighting does not change a face that looks straight at the camera.
  RenderOptions lit = o;
  lit.lighting = true;
  EXPECT_EQ(renderDistanceMap(V, F, values, lit).rgb, im.rgb);
}

TEST(Render, NearerTriangleHidesFartherOneInEitherOrder) {
  Eigen::MatrixX3d far, nearer;
  Eigen::MatrixX3i F;
  square(-5, far, F);
  square(1, nearer, F);           // the camera looks along -z: larger z is nearer
  nearer.col(0).array() += 0.5;   // overlaps the right half of the far square
  Eigen::MatrixX3d V(8, 3);
  V << far, nearer;
  Eigen::VectorXd values(8);
  values << 0, 0, 0, 0, 3, 3, 3, 3;
  Eigen::MatrixX3i farFirst(4, 3), nearFirst(4, 3);
  farFirst << F, F.array() + 4;
  nearFirst << F.array() + 4, F;
  const RenderOptions o = plainOptions();
  for (const Eigen::MatrixX3i& faces : {farFirst, nearFirst}) {
    const RenderLayout layout = renderLayout(V, faces, values, o);
    const Image im = renderDistanceMap(V, faces, values, o);
    EXPECT_EQ(pixelAt(im, layout, {0.75, 0.5, 0}), colorize(3, 0, 3, o.map));  // overlap: the nearer one
    EXPECT_EQ(pixelAt(im, layout, {0.25, 0.5, 0}), colorize(0, 0, 3, o.map));  // only the far one
    EXPECT_EQ(pixelAt(im, layout, {1.25, 0.5, 0}), colorize(3, 0, 3, o.map));  // only the near one
  }
  // A context mesh in front hides the main mesh, in its grey.
  ContextMesh wall;
  square(3, wall.vertices, wall.faces);
  wall.vertices.col(0).array() -= 0.5;
  std::vector<ContextMesh> context{wall};
  const RenderLayout layout = renderLayout(V, farFirst, values, o, context);
  const Image im = renderDistanceMap(V, farFirst, values, o, context);
  EXPECT_EQ(pixelAt(im, layout, {0.25, 0.5, 0}), wall.colour);
  EXPECT_EQ(pixelAt(im, layout, {1.25, 0.5, 0}), colorize(3, 0, 3, o.map));
}

TEST(Render, LargerXAppearsRightAndLargerYHigher) {
  Eigen::MatrixX3d V;
  Eigen::MatrixX3i F;
  square(0, V, F);
  const RenderOptions o = plainOptions();
  const auto valueAt = [&](const Eigen::VectorXd& values, const Eigen::Vector2d& pixel) {
    const Image im = renderDistanceMap(V, F, values, o);
    const Rgb c = im.at(static_cast<int>(pixel.x()), static_cast<int>(pixel.y()));
    double best = 0;  // value whose colour is nearest
    int bestDistance = 256;
    for (double v = 0; v <= 3; v += 0.01)
      if (colourDistance(colorize(v, 0, 3, o.map), c) < bestDistance) {
        bestDistance = colourDistance(colorize(v, 0, 3, o.map), c);
        best = v;
      }
    return best;
  };
  const RenderLayout layout = renderLayout(V, F, 3 * V.col(0), o);
  const Eigen::Vector2d left = layout.view.toPixel({0.1, 0.5, 0}), right = layout.view.toPixel({0.9, 0.5, 0});
  const Eigen::Vector2d low = layout.view.toPixel({0.5, 0.1, 0}), high = layout.view.toPixel({0.5, 0.9, 0});
  EXPECT_LT(left.x(), right.x());
  EXPECT_GT(low.y(), high.y());  // image y points down
  // The pictures agree with the projection: value = 3x grows to the right, value = 3y upwards.
  EXPECT_NEAR(valueAt(3 * V.col(0), left), 0.3, 0.1);
  EXPECT_NEAR(valueAt(3 * V.col(0), right), 2.7, 0.1);
  EXPECT_NEAR(valueAt(3 * V.col(1), low), 0.3, 0.1);
  EXPECT_NEAR(valueAt(3 * V.col(1), high), 2.7, 0.1);

  // Looking along +x with +z up: the camera's right is -y.
  RenderOptions side = o;
  side.viewDirection = Eigen::Vector3d::UnitX();
  side.up = Eigen::Vector3d::UnitZ();
  const RenderLayout sideLayout = renderLayout(V, F, 3 * V.col(0), side);
  EXPECT_TRUE(sideLayout.view.right.isApprox(-Eigen::Vector3d::UnitY()));
  EXPECT_TRUE(sideLayout.view.up.isApprox(Eigen::Vector3d::UnitZ()));
  EXPECT_GT(sideLayout.view.toPixel({0, 0, 0}).x(), sideLayout.view.toPixel({0, 1, 0}).x());
  EXPECT_GT(sideLayout.view.toPixel({0, 0, 0}).y(), sideLayout.view.toPixel({0, 0, 1}).y());
}

TEST(Render, IsoLinesAreDarkAtTheirValueOnly) {
  Eigen::MatrixX3d V;
  Eigen::MatrixX3i F;
  square(0, V, F);
  const Eigen::VectorXd values = 3 * V.col(0);
  RenderOptions o = plainOptions();
  o.isoValues = {1, 2};
  o.isoLineWidth = 2;
  const RenderLayout layout = renderLayout(V, F, values, o);
  const Image im = renderDistanceMap(V, F, values, o);
  for (double iso : o.isoValues) {
    EXPECT_LE(colourDistance(pixelAt(im, layout, {iso / 3, 0.5, 0}), o.isoColour), 10) << iso;
    // Two pixels off the line: the colour map again.
    const Eigen::Vector2d q = layout.view.toPixel({iso / 3, 0.5, 0});
    const int x = static_cast<int>(std::floor(q.x())) + 3, y = static_cast<int>(std::floor(q.y()));
    EXPECT_LE(colourDistance(im.at(x, y), colorize(3 * worldAtPixelCentre(layout, x, y).x(), 0, 3, o.map)), 1);
  }
  EXPECT_EQ(pixelAt(im, layout, {0.5, 0.5, 0}), renderDistanceMap(V, F, values, plainOptions()).at(
                                                     static_cast<int>(layout.view.toPixel({0.5, 0.5, 0}).x()),
                                                     static_cast<int>(layout.view.toPixel({0.5, 0.5, 0}).y())));
}

TEST(Render, TrianglesSharingEdgesLeaveNoCracks) {
  // A fan of 64 thin triangles around the origin with a constant value, oriented both ways.
  const int n = 64;
  Eigen::MatrixX3d V(n + 1, 3);
  Eigen::MatrixX3i F(n, 3);
  V.row(0).setZero();
  for (int i = 0; i < n; ++i) {
    const double a = 2 * M_PI * i / n;
    V.row(i + 1) << std::cos(a), std::sin(a), 0;
    if (i % 2) F.row(i) << 0, i + 1, (i + 1) % n + 1;
    else F.row(i) << 0, (i + 1) % n + 1, i + 1;
  }
  const Eigen::VectorXd values = Eigen::VectorXd::Constant(n + 1, 1);
  for (int supersample : {1, 2, 3}) {
    RenderOptions o = plainOptions();
    o.supersample = supersample;
    const RenderLayout layout = renderLayout(V, F, values, o);
    const Image im = renderDistanceMap(V, F, values, o);
    const Rgb inside = colorize(1, 0, 3, o.map);
    int checked = 0;
    for (int y = 0; y < im.height; ++y)
      for (int x = 0; x < im.width; ++x) {
        const Eigen::Vector2d centre(x + 0.5, y + 0.5);
        // well inside the inscribed polygon (radius cos(pi / n) mm), by more than a pixel
        if ((centre - layout.view.origin).norm() < 0.99 * layout.view.pixelsPerMm - 1.5) {
          ASSERT_EQ(im.at(x, y), inside) << "pixel " << x << ", " << y << ", supersample " << supersample;
          ++checked;
        }
      }
    EXPECT_GT(checked, 10000);
  }
}

TEST(Render, BackFaceCullingKeepsThePictureOfAClosedMesh) {
  // A UV sphere, faces turned counter-clockwise seen from outside; value = height.
  const int nu = 48, nv = 24;
  Eigen::MatrixX3d V(nu * (nv + 1), 3);
  for (int j = 0; j <= nv; ++j)
    for (int i = 0; i < nu; ++i) {
      const double theta = M_PI * j / nv, phi = 2 * M_PI * i / nu;
      V.row(j * nu + i) << std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi), std::cos(theta);
    }
  std::vector<Eigen::Vector3i> faces;
  for (int j = 0; j < nv; ++j)
    for (int i = 0; i < nu; ++i) {
      const int a = j * nu + i, b = j * nu + (i + 1) % nu, c = (j + 1) * nu + i, d = (j + 1) * nu + (i + 1) % nu;
      for (Eigen::Vector3i f : {Eigen::Vector3i(a, c, b), Eigen::Vector3i(b, c, d)}) {
        const Eigen::Vector3d A = V.row(f[0]), B = V.row(f[1]), C = V.row(f[2]);
        if ((B - A).cross(C - A).norm() < 1e-12) continue;  // at the poles
        if ((B - A).cross(C - A).dot(A + B + C) < 0) std::swap(f[1], f[2]);
        faces.push_back(f);
      }
    }
  Eigen::MatrixX3i F(static_cast<Eigen::Index>(faces.size()), 3);
  for (std::size_t k = 0; k < faces.size(); ++k) F.row(static_cast<Eigen::Index>(k)) = faces[k].transpose();
  const Eigen::VectorXd values = 1.5 * (V.col(2).array() + 1);
  RenderOptions o;
  o.isoValues = {1, 2};
  o.viewDirection = Eigen::Vector3d(0.3, -1, -0.4);
  o.up = Eigen::Vector3d::UnitZ();
  const Image all = renderDistanceMap(V, F, values, o);
  o.cullBackFaces = true;
  const Image culled = renderDistanceMap(V, F, values, o);
  EXPECT_EQ(culled.rgb, all.rgb);
  // Turned inside out, the near half is culled: the picture shows the inside of the far half.
  Eigen::MatrixX3i inverted = F;
  inverted.col(1).swap(inverted.col(2));
  EXPECT_NE(renderDistanceMap(V, inverted, values, o).rgb, all.rgb);
}

TEST(Render, NaNValuesAreDrawnAsNoData) {
  Eigen::MatrixX3d V;
  Eigen::MatrixX3i F;
  square(0, V, F);
  Eigen::VectorXd values = Eigen::VectorXd::Constant(4, 1);
  values[2] = kNaN;  // both triangles use vertex 2
  RenderOptions o = plainOptions();
  o.legend = true;
  o.width = 400;
  const RenderLayout layout = renderLayout(V, F, values, o);
  const Image im = renderDistanceMap(V, F, values, o);
  EXPECT_EQ(pixelAt(im, layout, {0.5, 0.5, 0}), kNoDataColour);
}

TEST(Render, LegendShowsTheColourMapFromHiAtTopToLoAtBottom) {
  Eigen::MatrixX3d V;
  Eigen::MatrixX3i F;
  square(0, V, F);
  const Eigen::VectorXd values = 3 * V.col(0);
  for (ColorMap map : {ColorMap::Sequential, ColorMap::Diverging}) {
    RenderOptions o;  // 800 x 600 with legend
    o.map = map;
    o.lo = map == ColorMap::Diverging ? -3 : 0;
    o.title = "Scaphoid to lunate";
    const RenderLayout layout = renderLayout(V, F, values, o);
    const Image im = renderDistanceMap(V, F, values, o);
    const PixelRect& bar = layout.colorBar;
    ASSERT_FALSE(bar.empty());
    EXPECT_GT(bar.height, 200);
    EXPECT_GE(bar.x, layout.plot.x + layout.plot.width);  // beside the plot
    EXPECT_FALSE(layout.titleBand.empty());
    EXPECT_GE(layout.plot.y, layout.titleBand.y + layout.titleBand.height);
    for (int column : {bar.x, bar.x + bar.width / 2, bar.x + bar.width - 1})
      for (int j = 0; j < bar.height; ++j) {
        const double v = o.hi - (j + 0.5) / bar.height * (o.hi - o.lo);
        ASSERT_EQ(im.at(column, bar.y + j), colorize(v, o.lo, o.hi, map)) << "row " << j;
      }
    EXPECT_LE(colourDistance(im.at(bar.x + 1, bar.y), colorize(o.hi, o.lo, o.hi, map)), 3);  // row centres: half a row in
    EXPECT_LE(colourDistance(im.at(bar.x + 1, bar.y + bar.height - 1), colorize(o.lo, o.lo, o.hi, map)), 3);
    // Tick labels in the text colour right of the bar; the title above the plot.
    int textPixels = 0, titlePixels = 0;
    for (int y = bar.y - 10; y < bar.y + bar.height + 10; ++y)
      for (int x = bar.x + bar.width + 1; x < o.width; ++x) textPixels += im.at(x, y) == o.textColour;
    for (int y = layout.titleBand.y; y < layout.titleBand.y + layout.titleBand.height; ++y)
      for (int x = 0; x < o.width; ++x) titlePixels += im.at(x, y) == o.textColour;
    EXPECT_GT(textPixels, 200);
    EXPECT_GT(titlePixels, 200);
  }
  // Without legend the plot takes the whole width.
  RenderOptions none;
  none.legend = false;
  const RenderLayout plain = renderLayout(V, F, values, none);
  EXPECT_TRUE(plain.colorBar.empty());
  EXPECT_EQ(plain.plot.width, none.width);
}

TEST(Render, BitmapFontDrawsGlyphsAtTheirCells) {
  EXPECT_EQ(textWidth("", 2), 0);
  EXPECT_EQ(textWidth("abc", 2), (3 * 6 - 1) * 2);
  Image im = Image::filled(40, 30, {255, 255, 255});
  drawText(im, 2, 3, "1-", 2, {0, 0, 0});
  // '1': its stem is column 2, rows 0..6 of the glyph; '-' is row 3, columns 0..4 of the next cell.
  for (int row = 1; row < 7; ++row) EXPECT_EQ(im.at(2 + 2 * 2, 3 + 2 * row), (Rgb{0, 0, 0})) << row;
  EXPECT_EQ(im.at(2 + 2 * 0, 3 + 2 * 3), (Rgb{255, 255, 255}));
  for (int col = 0; col < 5; ++col) EXPECT_EQ(im.at(2 + 12 + 2 * col + 1, 3 + 2 * 3 + 1), (Rgb{0, 0, 0})) << col;
  EXPECT_EQ(im.at(2 + 12 + 2, 3 + 2 * 2), (Rgb{255, 255, 255}));
  drawText(im, 35, 25, "clipped", 3, {0, 0, 0});  // off the edge: no throw
  EXPECT_THAT(inputError([&] { drawText(im, 0, 0, "x", 0, {0, 0, 0}); }), HasSubstr("text scale 0"));
}

TEST(Render, PngRoundTripsExactPixels) {
  Eigen::MatrixX3d V;
  Eigen::MatrixX3i F;
  square(0, V, F);
  RenderOptions o;
  o.width = 321;  // odd sizes catch stride errors
  o.height = 123;
  o.isoValues = {1.5};
  o.title = "round trip";
  const Image im = renderDistanceMap(V, F, 3 * V.col(0), o);
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "carpus_render_test";
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "picture.png").string();
  writePng(path, im);
  int w = 0, h = 0, channels = 0;
  unsigned char* data = stbi_load(path.c_str(), &w, &h, &channels, 3);
  ASSERT_NE(data, nullptr) << stbi_failure_reason();
  EXPECT_EQ(w, 321);
  EXPECT_EQ(h, 123);
  EXPECT_EQ(channels, 3);
  const std::vector<std::uint8_t> loaded(data, data + w * h * 3);
  stbi_image_free(data);
  EXPECT_EQ(loaded, im.rgb);
  // Written atomically: only the picture is left in the folder.
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) files += entry.is_regular_file();
  EXPECT_EQ(files, 1);
  std::filesystem::remove_all(dir);

  EXPECT_THAT(inputError([&] { writePng("/nonexistent-folder/picture.png", im); }),
              HasSubstr("/nonexistent-folder/picture.png"));
  Image broken = im;
  broken.rgb.pop_back();
  EXPECT_THAT(inputError([&] { writePng("/tmp/never-written.png", broken); }), HasSubstr("malformed image"));
  EXPECT_FALSE(std::filesystem::exists("/tmp/never-written.png"));
}

TEST(Render, BadInputThrowsNamingWhatIsWrong) {
  Eigen::MatrixX3d V;
  Eigen::MatrixX3i F;
  square(0, V, F);
  const Eigen::VectorXd values = Eigen::VectorXd::Zero(4);
  const RenderOptions o = plainOptions();
  const auto render = [&](const Eigen::MatrixX3d& V2, const Eigen::MatrixX3i& F2, const Eigen::VectorXd& values2,
                          const RenderOptions& o2, const std::vector<ContextMesh>& context = {}) {
    return inputError([&] { renderDistanceMap(V2, F2, values2, o2, context); });
  };
  EXPECT_THAT(render(V, F, Eigen::VectorXd::Zero(3), o), HasSubstr("values has 3 entries; expected one per vertex of V (4)"));
  Eigen::MatrixX3i badF = F;
  badF(1, 2) = 7;
  EXPECT_THAT(render(V, badF, values, o), HasSubstr("mesh face 1 has vertex index 7 (corner 2); expected an index in [0, 4)"));
  badF(1, 2) = -1;
  EXPECT_THAT(render(V, badF, values, o), HasSubstr("vertex index -1"));
  Eigen::MatrixX3d badV = V;
  badV(2, 1) = kNaN;
  EXPECT_THAT(render(badV, F, values, o), HasSubstr("mesh vertex 2 has a non-finite coordinate"));
  ContextMesh context;
  context.vertices = V;
  context.faces = badF;
  EXPECT_THAT(render(V, F, values, o, {context}), HasSubstr("context mesh 0 face 1 has vertex index -1"));
  for (auto [w, h] : {std::pair{15, 100}, std::pair{100, 8193}, std::pair{0, 0}}) {
    RenderOptions bad = o;
    bad.width = w;
    bad.height = h;
    EXPECT_THAT(render(V, F, values, bad), HasSubstr("must be in [16, 8192]")) << w << " x " << h;
  }
  RenderOptions bad = o;
  bad.up = Eigen::Vector3d(0, 0, 2);
  EXPECT_THAT(render(V, F, values, bad), HasSubstr("is parallel to viewDirection"));
  bad = o;
  bad.viewDirection.setZero();
  EXPECT_THAT(render(V, F, values, bad), HasSubstr("viewDirection"));
  bad = o;
  bad.lo = 3;
  EXPECT_THAT(render(V, F, values, bad), HasSubstr("colour-map range [3, 3]"));
  bad = o;
  bad.supersample = 5;
  EXPECT_THAT(render(V, F, values, bad), HasSubstr("supersample 5"));
  bad = o;
  bad.margin = 0.5;
  EXPECT_THAT(render(V, F, values, bad), HasSubstr("margin 0.5"));
  bad = o;
  bad.isoValues = {1, kNaN};
  EXPECT_THAT(render(V, F, values, bad), HasSubstr("isoValues[1]"));
  EXPECT_THAT(inputError([&] { renderLayout(V, badF, values, o); }), HasSubstr("vertex index -1"));
  EXPECT_THAT(inputError([] { Image::filled(4, 4, {}).at(4, 0); }), HasSubstr("pixel (4, 0) is outside the 4 x 4 image"));

  // NaN values and empty meshes are fine.
  Eigen::VectorXd nanValues = values;
  nanValues[0] = kNaN;
  EXPECT_NO_THROW(renderDistanceMap(V, F, nanValues, o));
  const Image empty = renderDistanceMap(Eigen::MatrixX3d(0, 3), Eigen::MatrixX3i(0, 3), Eigen::VectorXd(0), o);
  EXPECT_EQ(empty.at(100, 80), o.background);
}
