// Mesh writers (PLY, OBJ, STL, VTK legacy) and the mesh validation they run first. The whole file
// content is encoded in memory, then written through an AtomicFile, so a failure at any point
// leaves nothing (or the previous file) at the target path.
#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <set>

#include <Eigen/Geometry>

#include "carpus/surface/atomic_file.h"
#include "carpus/surface/error.h"
#include "file_util.h"
#include "carpus/surface/mesh_io.h"

namespace carpus {

using detail::lowerExtension;

namespace {

/// What makes `mesh` unwritable, or an empty string.
std::string meshProblem(const PolygonMesh& mesh) {
  const Eigen::Index nv = mesh.vertices.rows();
  for (Eigen::Index i = 0; i < nv; ++i)
    if (!mesh.vertices.row(i).allFinite())
      return detail::concat("vertex ", i, " has a non-finite coordinate (", mesh.vertices(i, 0), " ",
                            mesh.vertices(i, 1), " ", mesh.vertices(i, 2), ")");
  if (mesh.normals.rows() != 0 && mesh.normals.rows() != nv)
    return detail::concat("the mesh has ", mesh.normals.rows(), " normals but ", nv, " vertices");
  for (Eigen::Index i = 0; i < mesh.normals.rows(); ++i)
    if (!mesh.normals.row(i).allFinite()) return detail::concat("normal ", i, " has a non-finite component");
  for (const auto& s : mesh.scalars)
    if (s.values.size() != nv)
      return detail::concat("scalar array '", s.name, "' has ", s.values.size(), " values but the mesh has ", nv,
                            " vertices");
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    const auto& face = mesh.faces[f];
    if (face.size() < 3) return detail::concat("face ", f, " has ", face.size(), " vertices (at least 3 needed)");
    for (int v : face)
      if (v < 0 || v >= nv) return detail::concat("face ", f, " has vertex index ", v, " but the mesh has ", nv, " vertices");
  }
  return {};
}

// --- encoding helpers ----------------------------------------------------------------------------

void putNumber(std::string& out, double v) {  // shortest text that reads back to the same double
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, r.ptr);
}
void putNumber(std::string& out, long long v) {
  char buf[24];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, r.ptr);
}
void putNumber(std::string& out, int v) { putNumber(out, static_cast<long long>(v)); }

template <typename T>
void putBinary(std::string& out, T v, bool bigEndian) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  if (bigEndian) std::reverse(b, b + sizeof(T));  // little-endian host
  out.append(b, sizeof(T));
}

/// Names usable as one word in PLY/VTK headers: for PLY whitespace and control characters become
/// '_'; for VTK they (and '%') become %XX escapes, as VTK itself writes and decodes them. Empty names
/// become "scalar_<k>", duplicates and reserved names get a "_<n>" suffix.
std::vector<std::string> arrayNames(const PolygonMesh& mesh, std::set<std::string> taken, bool percentEncode) {
  std::vector<std::string> names;
  for (std::size_t k = 0; k < mesh.scalars.size(); ++k) {
    std::string n;
    for (const char c : mesh.scalars[k].name) {
      const unsigned char u = static_cast<unsigned char>(c);
      const bool plain = u > 32 && u < 127 && (c != '%' || !percentEncode);
      if (plain) {
        n += c;
      } else if (percentEncode) {
        const char* digits = "0123456789ABCDEF";
        n += '%';
        n += digits[u >> 4];
        n += digits[u & 15];
      } else {
        n += '_';
      }
    }
    if (n.empty()) n = "scalar_" + std::to_string(k);
    std::string unique = n;
    for (int i = 1; taken.count(unique); ++i) unique = n + "_" + std::to_string(i);
    taken.insert(unique);
    names.push_back(unique);
  }
  return names;
}

// --- formats -------------------------------------------------------------------------------------

// "n v0 v1 ... v(n-1)\n": a face as PLY and VTK ASCII write it.
void putFaceLine(std::string& out, const std::vector<int>& f) {
  putNumber(out, static_cast<long long>(f.size()));
  for (int v : f) {
    out += ' ';
    putNumber(out, v);
  }
  out += '\n';
}

std::string encodePly(const PolygonMesh& mesh, bool binary) {
  const Eigen::Index nv = mesh.vertices.rows();
  const bool normals = mesh.normals.rows() == nv && nv > 0;
  const auto names = arrayNames(mesh, {"x", "y", "z", "nx", "ny", "nz"}, false);
  bool bigFaces = false;
  for (const auto& f : mesh.faces) bigFaces = bigFaces || f.size() > 255;
  std::string out = "ply\nformat ";
  out += binary ? "binary_little_endian 1.0\n" : "ascii 1.0\n";
  out += "comment written by carpus\nelement vertex " + std::to_string(nv) + "\n";
  out += "property double x\nproperty double y\nproperty double z\n";
  if (normals) out += "property double nx\nproperty double ny\nproperty double nz\n";
  for (const auto& n : names) out += "property double " + n + "\n";
  out += "element face " + std::to_string(mesh.faces.size()) + "\n";
  out += bigFaces ? "property list int int vertex_indices\n" : "property list uchar int vertex_indices\n";
  out += "end_header\n";
  for (Eigen::Index i = 0; i < nv; ++i) {
    std::vector<double> row{mesh.vertices(i, 0), mesh.vertices(i, 1), mesh.vertices(i, 2)};
    if (normals) row.insert(row.end(), {mesh.normals(i, 0), mesh.normals(i, 1), mesh.normals(i, 2)});
    for (const auto& s : mesh.scalars) row.push_back(s.values(i));
    for (std::size_t k = 0; k < row.size(); ++k) {
      if (binary) {
        putBinary(out, row[k], false);
      } else {
        if (k) out += ' ';
        putNumber(out, row[k]);
      }
    }
    if (!binary) out += '\n';
  }
  for (const auto& f : mesh.faces) {
    if (binary) {
      if (bigFaces) putBinary(out, static_cast<std::int32_t>(f.size()), false);
      else putBinary(out, static_cast<std::uint8_t>(f.size()), false);
      for (int v : f) putBinary(out, static_cast<std::int32_t>(v), false);
    } else {
      putFaceLine(out, f);
    }
  }
  return out;
}

std::string encodeObj(const PolygonMesh& mesh) {
  const Eigen::Index nv = mesh.vertices.rows();
  const bool normals = mesh.normals.rows() == nv && nv > 0;
  std::string out = "# written by carpus: " + std::to_string(nv) + " vertices, " +
                    std::to_string(mesh.faces.size()) + " faces\n";
  for (Eigen::Index i = 0; i < nv; ++i) {
    out += "v";
    for (int k = 0; k < 3; ++k) {
      out += ' ';
      putNumber(out, mesh.vertices(i, k));
    }
    out += '\n';
  }
  if (normals)
    for (Eigen::Index i = 0; i < nv; ++i) {
      out += "vn";
      for (int k = 0; k < 3; ++k) {
        out += ' ';
        putNumber(out, mesh.normals(i, k));
      }
      out += '\n';
    }
  for (const auto& f : mesh.faces) {
    out += "f";
    for (int v : f) {
      out += ' ';
      putNumber(out, v + 1);
      if (normals) {
        out += "//";
        putNumber(out, v + 1);
      }
    }
    out += '\n';
  }
  return out;
}

std::string encodeStl(const PolygonMesh& mesh, const std::string& path) {
  std::size_t triangles = 0;
  for (const auto& f : mesh.faces) triangles += f.size() - 2;
  if (triangles > 0xffffffffULL) CARPUS_THROW_INPUT(path, ": too many triangles for STL (", triangles, ")");
  const double maxFloat = static_cast<double>(std::numeric_limits<float>::max());
  for (Eigen::Index i = 0; i < mesh.vertices.rows(); ++i)
    if (mesh.vertices.row(i).cwiseAbs().maxCoeff() > maxFloat)
      CARPUS_THROW_INPUT(path, ": cannot write STL: vertex ", i, " does not fit in a 32-bit float");
  std::string out(80, ' ');
  const char title[] = "binary STL written by carpus";  // must not start with "solid"
  std::memcpy(&out[0], title, sizeof title - 1);
  out.reserve(84 + 50 * triangles);
  putBinary(out, static_cast<std::uint32_t>(triangles), false);
  for (const auto& f : mesh.faces) {
    for (std::size_t i = 1; i + 1 < f.size(); ++i) {
      const Eigen::Vector3d a = mesh.vertices.row(f[0]), b = mesh.vertices.row(f[i]), c = mesh.vertices.row(f[i + 1]);
      Eigen::Vector3d n = (b - a).cross(c - a);
      const double len = n.norm();
      n = len > 0 && std::isfinite(len) ? Eigen::Vector3d(n / len) : Eigen::Vector3d::Zero();
      for (int k = 0; k < 3; ++k) putBinary(out, static_cast<float>(n(k)), false);
      for (const Eigen::Vector3d* p : {&a, &b, &c})
        for (int k = 0; k < 3; ++k) putBinary(out, static_cast<float>((*p)(k)), false);
      putBinary(out, static_cast<std::uint16_t>(0), false);
    }
  }
  return out;
}

std::string encodeVtk(const PolygonMesh& mesh, bool binary) {
  const Eigen::Index nv = mesh.vertices.rows();
  const bool normals = mesh.normals.rows() == nv && nv > 0;
  const auto names = arrayNames(mesh, {"Normals"}, true);
  std::string out = "# vtk DataFile Version 4.2\ncarpus mesh\n";
  out += binary ? "BINARY\n" : "ASCII\n";
  out += "DATASET POLYDATA\nPOINTS " + std::to_string(nv) + " double\n";
  auto putRows = [&](const Eigen::MatrixX3d& m) {
    for (Eigen::Index i = 0; i < m.rows(); ++i) {
      for (int k = 0; k < 3; ++k) {
        if (binary) {
          putBinary(out, m(i, k), true);
        } else {
          if (k) out += ' ';
          putNumber(out, m(i, k));
        }
      }
      if (!binary) out += '\n';
    }
    if (binary) out += '\n';
  };
  putRows(mesh.vertices);
  if (!mesh.faces.empty()) {
    std::size_t size = 0;
    for (const auto& f : mesh.faces) size += f.size() + 1;
    out += "POLYGONS " + std::to_string(mesh.faces.size()) + " " + std::to_string(size) + "\n";
    for (const auto& f : mesh.faces) {
      if (binary) {
        putBinary(out, static_cast<std::int32_t>(f.size()), true);
        for (int v : f) putBinary(out, static_cast<std::int32_t>(v), true);
      } else {
        putFaceLine(out, f);
      }
    }
    if (binary) out += '\n';
  }
  if (nv > 0 && (normals || !mesh.scalars.empty())) {
    out += "POINT_DATA " + std::to_string(nv) + "\n";
    for (std::size_t k = 0; k < mesh.scalars.size(); ++k) {
      out += "SCALARS " + names[k] + " double 1\nLOOKUP_TABLE default\n";
      const Eigen::VectorXd& v = mesh.scalars[k].values;
      for (Eigen::Index i = 0; i < nv; ++i) {
        if (binary) {
          putBinary(out, v(i), true);
        } else {
          putNumber(out, v(i));
          out += '\n';
        }
      }
      if (binary) out += '\n';
    }
    if (normals) {
      out += "NORMALS Normals double\n";
      putRows(mesh.normals);
    }
  }
  return out;
}

}  // namespace

void validateMesh(const PolygonMesh& mesh, const std::string& name) {
  const std::string problem = meshProblem(mesh);
  if (!problem.empty()) CARPUS_THROW_INPUT(name, ": invalid mesh: ", problem);
}

void writeMesh(const std::string& path, const PolygonMesh& mesh, const MeshWriteOptions& options) {
  const std::string ext = lowerExtension(path);
  if (ext != ".ply" && ext != ".obj" && ext != ".stl" && ext != ".vtk")
    CARPUS_THROW_INPUT(path, ": cannot write meshes with extension '", ext, "' (supported: .ply .obj .stl .vtk)");
  const std::string problem = meshProblem(mesh);
  if (!problem.empty()) CARPUS_THROW_INPUT(path, ": cannot write an invalid mesh: ", problem);
  std::string content;
  if (ext == ".ply") content = encodePly(mesh, options.ply == PlyEncoding::Binary);
  else if (ext == ".obj") content = encodeObj(mesh);
  else if (ext == ".stl") content = encodeStl(mesh, path);
  else content = encodeVtk(mesh, options.vtkBinary);
  AtomicFile file(path);
  file.stream().write(content.data(), static_cast<std::streamsize>(content.size()));
  file.commit();
}

}  // namespace carpus
