#include "carpus/kinematics/pose_io.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <istream>
#include <nlohmann/json.hpp>
#include <ostream>
#include <sstream>
#include <string_view>
#include <system_error>
#include <utility>

#include "carpus/surface/atomic_file.h"
#include "carpus/surface/error.h"

namespace carpus::kinematics {

namespace {

using Json = nlohmann::ordered_json;

std::string joinNames(const std::vector<std::string>& names) {
  if (names.empty()) return "(none)";
  std::string out;
  for (size_t i = 0; i < names.size(); ++i) {
    if (i > 0) out += ", ";
    out += names[i];
  }
  return out;
}

bool contains(const std::vector<std::string>& names, const std::string& name) {
  return std::find(names.begin(), names.end(), name) != names.end();
}

bool isSpace(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f' || c == '\n'; }

std::string_view trim(std::string_view s) {
  size_t b = 0, e = s.size();
  while (b < e && isSpace(s[b])) ++b;
  while (e > b && isSpace(s[e - 1])) --e;
  return s.substr(b, e - b);
}

bool isBlank(std::string_view s) { return trim(s).empty(); }

std::vector<std::string_view> splitWhitespace(std::string_view s) {
  std::vector<std::string_view> out;
  size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && isSpace(s[i])) ++i;
    const size_t b = i;
    while (i < s.size() && !isSpace(s[i])) ++i;
    if (i > b) out.push_back(s.substr(b, i - b));
  }
  return out;
}

// Parses a whole token as a double (a leading '+' is accepted). NaN/inf parse and are checked later.
bool parseDouble(std::string_view token, double& value) {
  if (!token.empty() && token.front() == '+') token.remove_prefix(1);
  if (token.empty()) return false;
  const char* end = token.data() + token.size();
  const auto res = std::from_chars(token.data(), end, value);
  return res.ec == std::errc() && res.ptr == end;
}

std::string formatDouble(double v) {
  char buf[64];
  const auto res = std::to_chars(buf, buf + sizeof(buf), v);  // shortest round-trip form
  return std::string(buf, res.ptr);
}

std::vector<std::string> readLines(std::istream& in) {
  std::vector<std::string> lines;
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (lines.empty() && line.compare(0, 3, "\xEF\xBB\xBF") == 0) line.erase(0, 3);  // UTF-8 BOM
    lines.push_back(line);
  }
  return lines;
}

std::ifstream openInput(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) CARPUS_THROW_INPUT(path, ": cannot open file for reading");
  return in;
}

RigidTransform finishPose(const RigidTransform& pose, const PoseReadOptions& options) {
  if (!options.projectToRotation) return pose;
  return RigidTransform{nearestRotation(pose.rotation), pose.translation};
}

void checkOptions(const PoseReadOptions& options) {
  if (!std::isfinite(options.rigidTolerance) || options.rigidTolerance < 0.0)
    CARPUS_THROW_INPUT("pose reading: rigidTolerance is ", options.rigidTolerance,
                       " (expected a finite number >= 0)");
}

void checkCsvName(const std::string& name, const char* what) {
  if (name.empty() || name.find_first_of(",\"\r\n") != std::string::npos || name.front() == '#' ||
      trim(name).size() != name.size())
    CARPUS_THROW_INPUT("CSV poses: ", what, " name '", name,
                       "' cannot be written (it is empty, contains ',', '\"' or a line break, starts with '#' "
                       "or has surrounding spaces)");
}

}  // namespace

// ---- PoseSeries --------------------------------------------------------------------------------------

PoseSeries::PoseSeries(std::string referencePosition) : reference_(std::move(referencePosition)) {
  if (reference_.empty()) CARPUS_THROW_INPUT("pose series: the reference position name is empty");
}

void PoseSeries::setReferencePosition(const std::string& name) {
  if (name.empty()) CARPUS_THROW_INPUT("pose series: the reference position name is empty");
  reference_ = name;
}

void PoseSeries::addBone(const std::string& bone) {
  if (bone.empty()) CARPUS_THROW_INPUT("pose series: empty bone name");
  if (!contains(bones_, bone)) bones_.push_back(bone);
}

void PoseSeries::addPosition(const std::string& position) {
  if (position.empty()) CARPUS_THROW_INPUT("pose series: empty position name");
  if (!contains(positions_, position)) positions_.push_back(position);
}

void PoseSeries::setPose(const std::string& bone, const std::string& position, const RigidTransform& pose) {
  addBone(bone);
  addPosition(position);
  poses_[bone][position] = pose;
}

bool PoseSeries::hasBone(const std::string& bone) const { return contains(bones_, bone); }

bool PoseSeries::hasPosition(const std::string& position) const {
  return position == reference_ || contains(positions_, position);
}

bool PoseSeries::hasStoredPose(const std::string& bone, const std::string& position) const {
  const auto it = poses_.find(bone);
  return it != poses_.end() && it->second.count(position) > 0;
}

bool PoseSeries::hasPose(const std::string& bone, const std::string& position) const {
  if (!hasBone(bone)) return false;
  return position == reference_ || hasStoredPose(bone, position);
}

void PoseSeries::throwUnknownBone(const std::string& bone) const {
  CARPUS_THROW_INPUT("unknown bone '", bone, "'; known bones: ", joinNames(bones_));
}

void PoseSeries::throwUnknownPosition(const std::string& position) const {
  std::vector<std::string> names;
  if (!contains(positions_, reference_)) names.push_back(reference_ + " (reference)");
  for (const std::string& p : positions_) names.push_back(p == reference_ ? p + " (reference)" : p);
  CARPUS_THROW_INPUT("unknown position '", position, "'; known positions: ", joinNames(names));
}

const RigidTransform& PoseSeries::pose(const std::string& bone, const std::string& position) const {
  static const RigidTransform kIdentity;
  if (!hasBone(bone)) throwUnknownBone(bone);
  if (!hasPosition(position)) throwUnknownPosition(position);
  const auto it = poses_.find(bone);
  if (it != poses_.end()) {
    const auto jt = it->second.find(position);
    if (jt != it->second.end()) return jt->second;
  }
  if (position == reference_) return kIdentity;
  CARPUS_THROW_INPUT("bone '", bone, "' has no pose in position '", position, "'");
}

RigidTransform PoseSeries::relativePose(const std::string& moving, const std::string& fixed,
                                        const std::string& position) const {
  return kinematics::relativePose(pose(fixed, position), pose(moving, position));
}

RigidTransform PoseSeries::relativeMotion(const std::string& moving, const std::string& fixed,
                                          const std::string& from, const std::string& to) const {
  return kinematics::relativeMotion(pose(fixed, from), pose(moving, from), pose(fixed, to), pose(moving, to));
}

int PoseSeries::size() const {
  size_t n = 0;
  for (const auto& [bone, byPosition] : poses_) n += byPosition.size();
  return static_cast<int>(n);
}

// ---- JSON --------------------------------------------------------------------------------------------

PoseSeries parsePosesJson(const std::string& text, const std::string& source, const PoseReadOptions& options) {
  checkOptions(options);
  Json root;
  try {
    root = Json::parse(text);
  } catch (const Json::exception& e) {  // parse_error, and out_of_range for a number like 1e400
    CARPUS_THROW_INPUT(source, ": invalid JSON: ", e.what());
  }
  if (!root.is_object()) CARPUS_THROW_INPUT(source, ": the top level must be a JSON object");
  if (root.contains("format") && root["format"] != "carpus-poses")
    CARPUS_THROW_INPUT(source, ": \"format\" is ", root["format"].dump(), ", expected \"carpus-poses\"");
  if (root.contains("version") && root["version"] != 1)
    CARPUS_THROW_INPUT(source, ": \"version\" is ", root["version"].dump(), ", this reader supports 1");
  if (root.contains("units") && root["units"] != "mm")
    CARPUS_THROW_INPUT(source, ": \"units\" is ", root["units"].dump(), ", expected \"mm\"");

  std::string reference = "reference";
  if (root.contains("reference")) {
    if (!root["reference"].is_string() || root["reference"].get<std::string>().empty())
      CARPUS_THROW_INPUT(source, ": \"reference\" must be a non-empty string");
    reference = root["reference"].get<std::string>();
  }
  PoseSeries series(reference);

  auto readNameList = [&](const char* key) {
    std::vector<std::string> names;
    if (!root.contains(key)) return names;
    const Json& list = root[key];
    if (!list.is_array()) CARPUS_THROW_INPUT(source, ": \"", key, "\" must be an array of names");
    for (const Json& item : list) {
      if (!item.is_string() || item.get<std::string>().empty())
        CARPUS_THROW_INPUT(source, ": \"", key, "\" must contain non-empty strings, found ", item.dump());
      const std::string name = item.get<std::string>();
      if (contains(names, name)) CARPUS_THROW_INPUT(source, ": \"", key, "\" lists '", name, "' twice");
      names.push_back(name);
    }
    return names;
  };
  const bool haveBones = root.contains("bones"), havePositions = root.contains("positions");
  const std::vector<std::string> bones = readNameList("bones");
  const std::vector<std::string> positions = readNameList("positions");
  for (const std::string& b : bones) series.addBone(b);
  for (const std::string& p : positions) series.addPosition(p);

  if (!root.contains("poses")) CARPUS_THROW_INPUT(source, ": missing \"poses\"");
  const Json& poses = root["poses"];
  if (!poses.is_object())
    CARPUS_THROW_INPUT(source, ": \"poses\" must be an object {bone: {position: 4x4 matrix}}");
  for (const auto& [bone, byPosition] : poses.items()) {
    if (bone.empty()) CARPUS_THROW_INPUT(source, ": \"poses\" has an empty bone name");
    if (haveBones && !contains(bones, bone))
      CARPUS_THROW_INPUT(source, ": bone '", bone, "' in \"poses\" is not listed in \"bones\" (",
                         joinNames(bones), ")");
    if (!byPosition.is_object())
      CARPUS_THROW_INPUT(source, ": bone ", bone, ": expected an object {position: 4x4 matrix}");
    series.addBone(bone);
    for (const auto& [position, matrixJson] : byPosition.items()) {
      const std::string context = source + ": bone " + bone + ", position " + position;
      if (position.empty()) CARPUS_THROW_INPUT(source, ": bone ", bone, ": empty position name");
      if (havePositions && !contains(positions, position))
        CARPUS_THROW_INPUT(context, ": position '", position, "' is not listed in \"positions\" (",
                           joinNames(positions), ")");
      if (!matrixJson.is_array() || (matrixJson.size() != 4 && matrixJson.size() != 3))
        CARPUS_THROW_INPUT(context, ": expected a 4x4 matrix as an array of 4 rows (or 3 rows, the last "
                           "row 0 0 0 1 implied)");
      Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
      for (size_t i = 0; i < matrixJson.size(); ++i) {
        const Json& row = matrixJson[i];
        if (!row.is_array() || row.size() != 4)
          CARPUS_THROW_INPUT(context, ": row ", i + 1, ": expected an array of 4 numbers, found ", row.dump());
        for (size_t j = 0; j < 4; ++j) {
          if (!row[j].is_number())
            CARPUS_THROW_INPUT(context, ": row ", i + 1, ": expected 4 numbers, found ", row[j].dump());
          m(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) = row[j].get<double>();
        }
      }
      series.setPose(bone, position,
                     finishPose(RigidTransform::fromMatrix4(m, context, options.rigidTolerance), options));
    }
  }
  return series;
}

PoseSeries readPosesJson(const std::string& path, const PoseReadOptions& options) {
  std::ifstream in = openInput(path);
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) CARPUS_THROW_INPUT(path, ": read error");
  return parsePosesJson(ss.str(), path, options);
}

std::string posesToJson(const PoseSeries& series) {
  auto str = [](const std::string& s) { return Json(s).dump(); };
  std::ostringstream os;
  os << "{\n  \"format\": \"carpus-poses\",\n  \"version\": 1,\n  \"units\": \"mm\",\n"
     << "  \"convention\": \"x_position = T x_reference\",\n"
     << "  \"reference\": " << str(series.referencePosition()) << ",\n  \"bones\": [";
  for (size_t i = 0; i < series.boneNames().size(); ++i) os << (i ? ", " : "") << str(series.boneNames()[i]);
  os << "],\n  \"positions\": [";
  for (size_t i = 0; i < series.positionNames().size(); ++i)
    os << (i ? ", " : "") << str(series.positionNames()[i]);
  os << "],\n  \"poses\": {";
  bool firstBone = true;
  for (const std::string& bone : series.boneNames()) {
    os << (firstBone ? "\n" : ",\n") << "    " << str(bone) << ": {";
    firstBone = false;
    bool firstPos = true;
    for (const std::string& position : series.positionNames()) {
      if (!series.hasStoredPose(bone, position)) continue;
      const Eigen::Matrix4d m = series.pose(bone, position).toMatrix4();
      os << (firstPos ? "\n" : ",\n") << "      " << str(position) << ": [";
      firstPos = false;
      for (int i = 0; i < 4; ++i) {
        os << (i ? ", [" : "[");
        for (int j = 0; j < 4; ++j) {
          if (!std::isfinite(m(i, j)))
            CARPUS_THROW_INPUT("JSON poses: bone ", bone, ", position ", position, ": non-finite entry");
          os << (j ? ", " : "") << formatDouble(m(i, j));
        }
        os << "]";
      }
      os << "]";
    }
    os << (firstPos ? "}" : "\n    }");
  }
  os << (firstBone ? "}\n}\n" : "\n  }\n}\n");
  return os.str();
}

void writePosesJson(const std::string& path, const PoseSeries& series) {
  const std::string text = posesToJson(series);
  writeFileAtomically(path, [&](std::ostream& out) { out << text; });
}

// ---- CSV ---------------------------------------------------------------------------------------------

namespace {
const char* const kCsvHeader = "position,bone,m00,m01,m02,m03,m10,m11,m12,m13,m20,m21,m22,m23";
}

PoseSeries parsePosesCsv(std::istream& in, const std::string& source, const PoseReadOptions& options) {
  checkOptions(options);
  const std::vector<std::string> lines = readLines(in);
  if (in.bad()) CARPUS_THROW_INPUT(source, ": read error");
  PoseSeries series;
  bool haveReference = false, haveHeader = false;
  std::map<std::pair<std::string, std::string>, size_t> seen;  // (position, bone) -> line
  for (size_t idx = 0; idx < lines.size(); ++idx) {
    const size_t lineNo = idx + 1;
    const std::string_view line = trim(lines[idx]);
    if (line.empty()) continue;
    if (line.front() == '#') {
      std::string_view rest = trim(line.substr(1));
      constexpr std::string_view kRef = "reference:";
      if (rest.substr(0, kRef.size()) == kRef) {
        const std::string name(trim(rest.substr(kRef.size())));
        if (name.empty()) CARPUS_THROW_INPUT(source, ": line ", lineNo, ": empty reference position name");
        if (haveReference) CARPUS_THROW_INPUT(source, ": line ", lineNo, ": second '# reference:' line");
        series.setReferencePosition(name);
        haveReference = true;
      }
      continue;
    }
    std::vector<std::string> fields;
    {
      size_t b = 0;
      while (true) {
        const size_t e = line.find(',', b);
        fields.emplace_back(trim(line.substr(b, e == std::string_view::npos ? std::string_view::npos : e - b)));
        if (e == std::string_view::npos) break;
        b = e + 1;
      }
    }
    if (!haveHeader) {
      std::string joined;
      for (size_t k = 0; k < fields.size(); ++k) joined += (k ? "," : "") + fields[k];
      if (joined != kCsvHeader)
        CARPUS_THROW_INPUT(source, ": line ", lineNo, ": expected the header \"", kCsvHeader, "\"");
      haveHeader = true;
      continue;
    }
    if (fields.size() != 14)
      CARPUS_THROW_INPUT(source, ": line ", lineNo, ": expected 14 fields (position, bone, 12 numbers), found ",
                         fields.size());
    const std::string& position = fields[0];
    const std::string& bone = fields[1];
    if (position.empty() || bone.empty())
      CARPUS_THROW_INPUT(source, ": line ", lineNo, ": empty ", position.empty() ? "position" : "bone", " name");
    const auto key = std::make_pair(position, bone);
    if (const auto it = seen.find(key); it != seen.end())
      CARPUS_THROW_INPUT(source, ": line ", lineNo, ": second pose of bone ", bone, " in position ", position,
                         " (first on line ", it->second, ")");
    seen.emplace(key, lineNo);
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    for (int k = 0; k < 12; ++k) {
      const std::string& token = fields[static_cast<size_t>(k + 2)];
      double v = 0.0;
      if (!parseDouble(token, v))
        CARPUS_THROW_INPUT(source, ": line ", lineNo, ": field m", k / 4, k % 4, " is '", token,
                           "', not a number");
      m(k / 4, k % 4) = v;
    }
    const std::string context =
        source + ": line " + std::to_string(lineNo) + " (bone " + bone + ", position " + position + ")";
    series.setPose(bone, position, finishPose(RigidTransform::fromMatrix4(m, context, options.rigidTolerance), options));
  }
  if (!haveHeader) CARPUS_THROW_INPUT(source, ": no header line \"", kCsvHeader, "\" (empty file?)");
  return series;
}

PoseSeries readPosesCsv(const std::string& path, const PoseReadOptions& options) {
  std::ifstream in = openInput(path);
  return parsePosesCsv(in, path, options);
}

void writePosesCsv(std::ostream& out, const PoseSeries& series) {
  checkCsvName(series.referencePosition(), "reference position");
  for (const std::string& b : series.boneNames()) checkCsvName(b, "bone");
  for (const std::string& p : series.positionNames()) checkCsvName(p, "position");
  out << "# carpus poses: x_position = T x_reference, mm; m_ij = row i, column j of T\n"
      << "# reference: " << series.referencePosition() << "\n"
      << kCsvHeader << "\n";
  for (const std::string& position : series.positionNames()) {
    for (const std::string& bone : series.boneNames()) {
      if (!series.hasStoredPose(bone, position)) continue;
      const Eigen::Matrix4d m = series.pose(bone, position).toMatrix4();
      out << position << "," << bone;
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 4; ++j) out << "," << formatDouble(m(i, j));
      out << "\n";
    }
  }
}

void writePosesCsv(const std::string& path, const PoseSeries& series) {
  writeFileAtomically(path, [&](std::ostream& out) { writePosesCsv(out, series); });
}

// ---- Motion files ------------------------------------------------------------------------------------

const std::array<std::string, 15>& motionFileBones() {
  static const std::array<std::string, 15> bones{"rad", "uln", "sca", "lun", "trq", "pis", "tpd", "tpm",
                                                 "cap", "ham", "mc1", "mc2", "mc3", "mc4", "mc5"};
  return bones;
}

std::vector<RigidTransform> parseMotionFile(std::istream& in, const std::string& source,
                                            const PoseReadOptions& options) {
  checkOptions(options);
  constexpr size_t kBones = 15, kLines = 4 * kBones;
  const std::vector<std::string> lines = readLines(in);
  if (in.bad()) CARPUS_THROW_INPUT(source, ": read error");
  const auto& bones = motionFileBones();
  // Number of data lines: up to the last non-blank line.
  size_t dataLines = lines.size();
  while (dataLines > 0 && isBlank(lines[dataLines - 1])) --dataLines;

  auto where = [&](size_t idx) {
    const size_t block = idx / 4, row = idx % 4;
    std::string s = source + ": line " + std::to_string(idx + 1) + " (bone " + bones[block] + ", ";
    s += row < 3 ? "row " + std::to_string(row + 1) + ")" : std::string("translation)");
    return s;
  };

  std::vector<RigidTransform> poses;
  poses.reserve(kBones);
  Eigen::Matrix3d r;
  Eigen::Vector3d t;
  for (size_t idx = 0; idx < std::min(dataLines, kLines); ++idx) {
    const std::vector<std::string_view> tokens = splitWhitespace(lines[idx]);
    if (tokens.empty())
      CARPUS_THROW_INPUT(where(idx), ": blank line inside the 15 bone blocks (blank lines are allowed only at "
                         "the end of the file)");
    if (tokens.size() != 3)
      CARPUS_THROW_INPUT(where(idx), ": expected 3 numbers, found ", tokens.size());
    Eigen::Vector3d v;
    for (int k = 0; k < 3; ++k) {
      const std::string_view tok = tokens[static_cast<size_t>(k)];
      double x = 0.0;
      if (!parseDouble(tok, x)) CARPUS_THROW_INPUT(where(idx), ": '", std::string(tok), "' is not a number");
      if (!std::isfinite(x))
        CARPUS_THROW_INPUT(where(idx), ": value ", k + 1, " is '", std::string(tok), "' (expected a finite number)");
      v(k) = x;
    }
    const size_t row = idx % 4;
    if (row < 3) {
      r.row(static_cast<Eigen::Index>(row)) = v.transpose();
    } else {
      const size_t block = idx / 4;
      const std::string context = source + ": lines " + std::to_string(4 * block + 1) + "-" +
                                  std::to_string(4 * block + 4) + " (bone " + bones[block] + ")";
      t = v;
      poses.push_back(finishPose(RigidTransform::fromRotationTranslation(r, t, context, options.rigidTolerance),
                                 options));
    }
  }
  if (dataLines < kLines) {
    const size_t complete = dataLines / 4;
    CARPUS_THROW_INPUT(source, ": too few blocks: ", dataLines, " data lines hold ", complete,
                       " complete bone block", complete == 1 ? "" : "s", " of 15 (expected 60 lines: 15 blocks of "
                       "4 lines, bones ", joinNames({bones.begin(), bones.end()}), "); first incomplete: bone ",
                       bones[complete]);
  }
  if (dataLines > kLines) {
    size_t extra = kLines;
    while (isBlank(lines[extra])) ++extra;
    CARPUS_THROW_INPUT(source, ": line ", extra + 1,
                       ": unexpected data after the 15 bone blocks (60 lines); only blank lines may follow");
  }
  return poses;
}

std::vector<RigidTransform> readMotionFile(const std::string& path, const PoseReadOptions& options) {
  std::ifstream in = openInput(path);
  return parseMotionFile(in, path, options);
}

void addMotionFile(PoseSeries& series, const std::string& path, const std::string& position,
                   const PoseReadOptions& options) {
  const std::vector<RigidTransform> poses = readMotionFile(path, options);
  const auto& bones = motionFileBones();
  for (size_t b = 0; b < bones.size(); ++b) series.setPose(bones[b], position, poses[b]);
}

void writeMotionFile(std::ostream& out, const PoseSeries& series, const std::string& position) {
  std::vector<RigidTransform> poses;
  for (const std::string& bone : motionFileBones()) poses.push_back(series.pose(bone, position));
  for (const RigidTransform& p : poses) {
    if (!p.rotation.allFinite() || !p.translation.allFinite())
      CARPUS_THROW_INPUT("Motion file: position ", position, ": a pose has a non-finite entry");
    for (int i = 0; i < 3; ++i)
      out << formatDouble(p.rotation(i, 0)) << '\t' << formatDouble(p.rotation(i, 1)) << '\t'
          << formatDouble(p.rotation(i, 2)) << '\n';
    out << formatDouble(p.translation(0)) << '\t' << formatDouble(p.translation(1)) << '\t'
        << formatDouble(p.translation(2)) << '\n';
  }
}

void writeMotionFile(const std::string& path, const PoseSeries& series, const std::string& position) {
  // Look up all poses before creating the file, so a missing pose leaves no file behind.
  std::ostringstream text;
  writeMotionFile(text, series, position);
  writeFileAtomically(path, [&](std::ostream& out) { out << text.str(); });
}

}  // namespace carpus::kinematics
