// Text point clouds (.xyz .csv .pts .txt) and mesh files read as point clouds.
#include "carpus/surface/point_cloud_io.h"

#include <sys/stat.h>

#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <vector>

#include "carpus/surface/atomic_file.h"
#include "carpus/surface/error.h"
#include "file_util.h"

namespace carpus {

using detail::lowerExtension;
using detail::readWholeFile;
using detail::parseDouble;

namespace {

bool isTextCloud(const std::string& ext) { return ext == ".xyz" || ext == ".csv" || ext == ".pts" || ext == ".txt"; }

inline bool isBlank(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v'; }

std::string_view trim(std::string_view s) {
  while (!s.empty() && isBlank(s.front())) s.remove_prefix(1);
  while (!s.empty() && isBlank(s.back())) s.remove_suffix(1);
  return s;
}

std::string shown(std::string_view s) {
  std::string r;
  for (std::size_t i = 0; i < s.size() && i < 40; ++i) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    r += (c >= 32 && c < 127) ? static_cast<char>(c) : '?';
  }
  if (s.size() > 40) r += "...";
  return "'" + r + "'";
}

/// Splits at commas or semicolons when the line has any (empty fields kept, to be reported),
/// otherwise at whitespace.
void splitColumns(std::string_view line, std::vector<std::string_view>& out) {
  out.clear();
  if (line.find_first_of(",;") != std::string_view::npos) {
    std::size_t b = 0;
    for (;;) {
      const std::size_t e = line.find_first_of(",;", b);
      out.push_back(trim(line.substr(b, e == std::string_view::npos ? std::string_view::npos : e - b)));
      if (e == std::string_view::npos) break;
      b = e + 1;
    }
    return;
  }
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && isBlank(line[i])) ++i;
    const std::size_t b = i;
    while (i < line.size() && !isBlank(line[i])) ++i;
    if (i > b) out.push_back(line.substr(b, i - b));
  }
}

void putNumber(std::string& out, double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, r.ptr);
}

}  // namespace

PointCloud parsePointCloudText(std::string_view content, const std::string& name, const MeshReadOptions& options) {
  if (!std::isfinite(options.unitScale) || !(options.unitScale > 0))
    CARPUS_THROW_INPUT(name, ": MeshReadOptions::unitScale must be positive and finite, got ", options.unitScale);
  std::vector<double> pts, nrm;
  std::vector<std::string_view> cols;
  std::size_t columns = 0, firstDataLine = 0, lineNo = 0, pos = 0;
  bool sawContent = false;
  long long declared = -1;
  while (pos < content.size()) {
    std::size_t e = content.find('\n', pos);
    if (e == std::string_view::npos) e = content.size();
    std::string_view line = content.substr(pos, e - pos);
    pos = e + 1;
    ++lineNo;
    const std::size_t hash = line.find('#');
    if (hash != std::string_view::npos) line = line.substr(0, hash);
    line = trim(line);
    if (line.empty()) continue;
    splitColumns(line, cols);
    const bool firstContent = !sawContent;
    sawContent = true;
    double v[6] = {0, 0, 0, 0, 0, 0};
    std::size_t bad = cols.size();
    for (std::size_t k = 0; k < cols.size(); ++k) {
      double x = 0;
      if (!parseDouble(cols[k], x)) {
        bad = k;
        break;
      }
      if (k < 6) v[k] = x;
    }
    if (bad < cols.size()) {
      if (firstContent) continue;  // a header line such as "x y z" or "X,Y,Z,NX,NY,NZ"
      if (cols[bad].empty()) CARPUS_THROW_INPUT(name, ": line ", lineNo, ": column ", bad + 1, " is empty");
      CARPUS_THROW_INPUT(name, ": line ", lineNo, ": ", shown(cols[bad]), " (column ", bad + 1, ") is not a number");
    }
    if (cols.size() == 1 && columns == 0 && declared < 0 && pts.empty()) {  // .pts style point count
      if (!(v[0] >= 0 && v[0] == std::floor(v[0]) && v[0] < 9e18))
        CARPUS_THROW_INPUT(name, ": line ", lineNo, ": a single value ", shown(cols[0]),
                           " must be the point count (a non-negative integer)");
      declared = static_cast<long long>(v[0]);
      continue;
    }
    if (columns == 0) {
      if (cols.size() != 3 && cols.size() != 6)
        CARPUS_THROW_INPUT(name, ": line ", lineNo, ": expected 3 columns (x y z) or 6 (x y z nx ny nz), found ",
                           cols.size());
      columns = cols.size();
      firstDataLine = lineNo;
    } else if (cols.size() != columns) {
      CARPUS_THROW_INPUT(name, ": line ", lineNo, ": found ", cols.size(), " columns but the first point (line ",
                         firstDataLine, ") has ", columns);
    }
    const std::size_t index = pts.size() / 3;
    if (!std::isfinite(v[0]) || !std::isfinite(v[1]) || !std::isfinite(v[2]))
      CARPUS_THROW_INPUT(name, ": line ", lineNo, ": point ", index, " has a non-finite coordinate");
    pts.insert(pts.end(), v, v + 3);
    if (columns == 6) {
      if (!std::isfinite(v[3]) || !std::isfinite(v[4]) || !std::isfinite(v[5]))
        CARPUS_THROW_INPUT(name, ": line ", lineNo, ": point ", index, " has a non-finite normal");
      nrm.insert(nrm.end(), v + 3, v + 6);
    }
  }
  const Eigen::Index n = static_cast<Eigen::Index>(pts.size() / 3);
  if (declared >= 0 && declared != n)
    CARPUS_THROW_INPUT(name, ": the point count line says ", declared, " points but the file has ", n);
  PointCloud cloud;
  cloud.points.resize(n, 3);
  for (Eigen::Index i = 0; i < n; ++i)
    for (int k = 0; k < 3; ++k) cloud.points(i, k) = pts[static_cast<std::size_t>(3 * i + k)] * options.unitScale;
  if (columns == 6) {
    cloud.normals.resize(n, 3);
    for (Eigen::Index i = 0; i < n; ++i)
      for (int k = 0; k < 3; ++k) cloud.normals(i, k) = nrm[static_cast<std::size_t>(3 * i + k)];
  }
  if (options.unitScale != 1.0 && !cloud.points.allFinite())
    CARPUS_THROW_INPUT(name, ": a point is not finite after scaling by unitScale ", options.unitScale);
  return cloud;
}

PointCloud readPointCloudWithNormals(const std::string& path, const MeshReadOptions& options) {
  const std::string ext = lowerExtension(path);
  if (isTextCloud(ext)) return parsePointCloudText(readWholeFile(path), path, options);
  if (isMeshFileExtension(path)) {
    PolygonMesh mesh = readMesh(path, options);
    return PointCloud{std::move(mesh.vertices), std::move(mesh.normals)};
  }
  CARPUS_THROW_INPUT(path, ": unknown point cloud file extension '", ext,
                     "' (expected .xyz .csv .pts .txt or a mesh format .obj .off .ply .stl .vtk .iv .wrl)");
}

Eigen::MatrixX3d readPointCloud(const std::string& path, const MeshReadOptions& options) {
  return readPointCloudWithNormals(path, options).points;
}

void writePointCloud(const std::string& path, const Eigen::MatrixX3d& points) {
  writePointCloud(path, PointCloud{points, Eigen::MatrixX3d()});
}

void writePointCloud(const std::string& path, const PointCloud& cloud) {
  const std::string ext = lowerExtension(path);
  if (ext != ".xyz" && ext != ".txt" && ext != ".csv")
    CARPUS_THROW_INPUT(path, ": cannot write point clouds with extension '", ext, "' (supported: .xyz .txt .csv)");
  const Eigen::Index n = cloud.points.rows();
  const bool normals = cloud.normals.rows() != 0;
  if (normals && cloud.normals.rows() != n)
    CARPUS_THROW_INPUT(path, ": cannot write point cloud: ", cloud.normals.rows(), " normals for ", n, " points");
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!cloud.points.row(i).allFinite())
      CARPUS_THROW_INPUT(path, ": cannot write point cloud: point ", i, " has a non-finite coordinate");
    if (normals && !cloud.normals.row(i).allFinite())
      CARPUS_THROW_INPUT(path, ": cannot write point cloud: normal ", i, " has a non-finite component");
  }
  const bool csv = ext == ".csv";
  const char sep = csv ? ',' : ' ';
  std::string out;
  if (csv) out = normals ? "x,y,z,nx,ny,nz\n" : "x,y,z\n";
  for (Eigen::Index i = 0; i < n; ++i) {
    for (int k = 0; k < 3; ++k) {
      if (k) out += sep;
      putNumber(out, cloud.points(i, k));
    }
    for (int k = 0; normals && k < 3; ++k) {
      out += sep;
      putNumber(out, cloud.normals(i, k));
    }
    out += '\n';
  }
  AtomicFile file(path);
  file.stream().write(out.data(), static_cast<std::streamsize>(out.size()));
  file.commit();
}

}  // namespace carpus
