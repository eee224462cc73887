// SPDX-License-Identifier: Apache-2.0
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <charconv>
#include <cstring>
#include <set>

#include "hmdtrack/error.hpp"
#include "hmdtrack/recording.hpp"
#include "record/layout.hpp"
#include "util/files.hpp"
#include "util/yaml_fields.hpp"

namespace fs = std::filesystem;

namespace hmdtrack {
namespace {

using detail::Fields;

RecordingInfo parse_recording_info(const fs::path& file) {
  const std::string source = file.string();
  if (!fs::is_regular_file(file)) {
    throw Error(source + ": missing (expected the recording's description; see docs/recording-format.md)");
  }
  Fields f(detail::parse_yaml(detail::read_file(file), source), source);
  RecordingInfo info;
  info.format_version = static_cast<int>(f.integer("format_version"));
  if (info.format_version != detail::kRecordingFormatVersion) {
    f.fail("format_version", "this hmdtrack reads version " + std::to_string(detail::kRecordingFormatVersion) +
                                 ", the file has " + std::to_string(info.format_version));
  }
  f.only({"format_version", "domain", "headset_id", "groundtruth", "metadata"});
  info.domain = f.string("domain");
  if (info.domain != "real" && info.domain != "synthetic") f.fail("domain", "expected 'real' or 'synthetic', got '" + info.domain + "'");
  info.headset_id = f.optional_string("headset_id").value_or("");
  if (f.has("groundtruth")) info.groundtruth = f.strings("groundtruth");
  for (const std::string& file : info.groundtruth) {
    const bool known = file.size() > 4 && (file.compare(file.size() - 4, 4, ".csv") == 0 || file.compare(file.size() - 5, 5, ".yaml") == 0);
    if (!detail::is_plain_filename(file) || !known) {
      f.fail("groundtruth", "'" + file + "' is not a plain file name ending in .csv (a table) or .yaml (transforms)");
    }
  }
  if (f.has("metadata")) {
    for (auto& [k, v] : f.scalar_map("metadata")) info.metadata[k] = v;
  }
  return info;
}

CameraInfo parse_sensor(const fs::path& file, const std::string& name) {
  const std::string source = file.string();
  if (!fs::is_regular_file(file)) throw Error(source + ": missing (every camera folder needs one)");
  Fields f(detail::parse_yaml(detail::read_file(file), source), source);
  CameraInfo cam;
  cam.name = name;
  if (f.has("sensor_type") && f.string("sensor_type") != "camera") f.fail("sensor_type", "expected 'camera'");
  const std::string role = f.string("role");
  auto parsed_role = role_from_string(role);
  if (!parsed_role) f.fail("role", "expected mouth, eye_left, eye_right or rig, got '" + role + "'");
  cam.role = *parsed_role;
  std::vector<double> res = f.numbers("resolution", 2);
  for (double v : res) {
    if (v < 1 || v > detail::kMaxImageSide || v != static_cast<int>(v)) {
      f.fail("resolution", "expected [width, height] as integers in 1.." + std::to_string(detail::kMaxImageSide));
    }
  }
  cam.width = static_cast<int>(res[0]);
  cam.height = static_cast<int>(res[1]);
  if (f.has("pixel_format")) {
    auto format = pixel_format_from_string(f.string("pixel_format"));
    // A recording holds PNG images: gray8 or gray16 (a YUYV camera is recorded as its Y plane).
    if (!format || *format == PixelFormat::yuyv) f.fail("pixel_format", "expected gray8 or gray16");
    cam.format = *format;
  }
  cam.rate_hz = f.number("rate_hz");
  if (!(cam.rate_hz > 0 && cam.rate_hz < 100000)) f.fail("rate_hz", "expected a rate in Hz above 0");
  cam.camera_model = f.optional_string("camera_model").value_or("pinhole");
  if (f.has("intrinsics")) {
    std::vector<double> k = f.numbers("intrinsics", 4);
    std::copy(k.begin(), k.end(), cam.intrinsics.begin());
  }
  cam.distortion_model = f.optional_string("distortion_model").value_or("radial-tangential");
  if (f.has("distortion_coefficients")) cam.distortion = f.numbers("distortion_coefficients");
  if (f.has("T_BS")) {
    Fields t = f.map("T_BS");
    if (t.integer("rows") != 4 || t.integer("cols") != 4) t.fail("rows", "expected a 4x4 matrix");
    std::vector<double> data = t.numbers("data", 16);
    std::copy(data.begin(), data.end(), cam.T_BS.begin());
  }
  return cam;
}

std::vector<FrameEntry> parse_data_csv(const fs::path& file, const fs::path& data_folder) {
  const std::string source = file.string();
  if (!fs::is_regular_file(file)) throw Error(source + ": missing (expected '" + detail::kDataCsvHeader + "' and one row per frame)");
  const std::string text = detail::read_file(file);
  std::vector<FrameEntry> frames;
  bool header_seen = false;
  detail::for_each_line(text, [&](std::size_t line_no, std::string_view line) {
    if (line.front() == '#') {
      if (line_no != 1) throw_at(source, line_no, "a comment line is allowed only as the header on line 1");
      header_seen = true;
      return;
    }
    if (!header_seen) throw_at(source, line_no, std::string("expected the header '") + detail::kDataCsvHeader + "' first");
    auto fields = detail::split_fields(line, ',');
    if (fields.size() != 2) {
      throw_at(source, line_no, "expected 2 fields 'timestamp,filename', got " + std::to_string(fields.size()));
    }
    FrameEntry entry;
    if (!detail::parse_int64(fields[0], entry.timestamp) || entry.timestamp < 0) {
      throw_at(source, line_no, "timestamp '" + std::string(fields[0]) + "' is not a non-negative integer (nanoseconds)");
    }
    if (!frames.empty() && entry.timestamp <= frames.back().timestamp) {
      throw_at(source, line_no, "timestamp " + std::to_string(entry.timestamp) + " is not after the previous row's " +
                                    std::to_string(frames.back().timestamp) + " (timestamps must increase)");
    }
    entry.filename = std::string(fields[1]);
    if (!detail::is_plain_filename(entry.filename)) {
      throw_at(source, line_no, "filename '" + entry.filename + "' must be a plain file name inside data/");
    }
    if (!fs::is_regular_file(data_folder / entry.filename)) {
      throw_at(source, line_no, "image " + (data_folder / entry.filename).string() + " does not exist");
    }
    frames.push_back(std::move(entry));
  });
  if (!header_seen) throw_at(source, 1, std::string("expected the header '") + detail::kDataCsvHeader + "'");
  return frames;
}

}  // namespace

RecordingReader::RecordingReader(const fs::path& root) : root_(root) {
  if (!fs::is_directory(root)) throw Error(root.string() + ": not a folder (expected a recording, see docs/recording-format.md)");
  info_ = parse_recording_info(root / detail::kRecordingFile);
  const fs::path body = root / detail::kBodyFolder;
  if (!fs::is_directory(body)) throw Error(body.string() + ": missing (expected camera folders mav0/cam0, mav0/cam1, ...)");

  std::vector<std::pair<int, std::string>> names;
  for (const auto& entry : fs::directory_iterator(body)) {
    const std::string name = entry.path().filename().string();
    if (!entry.is_directory() || name.size() < 4 || name.rfind("cam", 0) != 0) continue;
    std::int64_t index = 0;
    if (!detail::parse_int64(std::string_view(name).substr(3), index) || index < 0 || index > 1000) continue;
    names.emplace_back(static_cast<int>(index), name);
  }
  std::sort(names.begin(), names.end());
  if (names.empty()) throw Error(body.string() + ": no camera folders (expected cam0, cam1, ...)");

  std::set<CameraRole> roles;
  for (const auto& [index, name] : names) {
    const fs::path folder = body / name;
    CameraInfo cam = parse_sensor(folder / detail::kSensorFile, name);
    if (cam.role != CameraRole::rig && !roles.insert(cam.role).second) {
      throw_field((folder / detail::kSensorFile).string(), "role", "role '" + std::string(to_string(cam.role)) + "' is already taken by another camera");
    }
    frames_.push_back(parse_data_csv(folder / detail::kDataCsv, folder / detail::kDataFolder));
    cameras_.push_back(std::move(cam));
  }
  for (const std::string& file : info_.groundtruth) {
    const fs::path path = root / detail::kGroundTruthFolder / file;
    if (!fs::is_regular_file(path)) {
      throw_field((root / detail::kRecordingFile).string(), "groundtruth", "lists '" + file + "' but " + path.string() + " does not exist");
    }
  }
}

const std::vector<FrameEntry>& RecordingReader::frames(std::size_t camera) const { return frames_.at(camera); }

std::size_t RecordingReader::camera_for_role(CameraRole role) const {
  for (std::size_t i = 0; i < cameras_.size(); ++i) {
    if (cameras_[i].role == role) return i;
  }
  throw Error(root_.string() + ": no camera with role '" + std::string(to_string(role)) + "' (sensor.yaml field 'role')");
}

fs::path RecordingReader::image_path(std::size_t camera, std::size_t index) const {
  return root_ / detail::kBodyFolder / cameras_.at(camera).name / detail::kDataFolder / frames_.at(camera).at(index).filename;
}

void RecordingReader::read_image(std::size_t camera, std::size_t index, Image& out) const {
  const CameraInfo& cam = cameras_.at(camera);
  const fs::path path = image_path(camera, index);
  const std::string source = path.string();
  // Decode from memory so that a file that vanished or cannot be read gets its own message.
  const std::string bytes = detail::read_file(path);
  cv::Mat mat;
  try {
    mat = cv::imdecode(cv::Mat(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data())), cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    throw Error(source + ": cannot decode image: " + e.what());
  }
  if (mat.empty()) throw Error(source + ": cannot decode image (expected a PNG)");
  const int expected_depth = cam.format == PixelFormat::gray16 ? CV_16U : CV_8U;
  auto describe = [](const cv::Mat& m) {
    return std::to_string(m.cols) + "x" + std::to_string(m.rows) + " with " + std::to_string(m.channels()) +
           " channel(s) of " + (m.depth() == CV_8U ? "8" : m.depth() == CV_16U ? "16" : "other") + "-bit";
  };
  if (mat.channels() != 1 || mat.depth() != expected_depth || mat.cols != cam.width || mat.rows != cam.height) {
    throw Error(source + ": image is " + describe(mat) + ", expected " + std::to_string(cam.width) + "x" +
                std::to_string(cam.height) + " " + std::string(to_string(cam.format)) + " (sensor.yaml of " + cam.name + ")");
  }
  out.reset(cam.width, cam.height, cam.format);
  const std::size_t row = static_cast<std::size_t>(out.stride());
  for (int y = 0; y < mat.rows; ++y) std::memcpy(out.data() + row * static_cast<std::size_t>(y), mat.ptr(y), row);
}

bool RecordingReader::has_groundtruth(const std::string& file) const {
  return std::find(info_.groundtruth.begin(), info_.groundtruth.end(), file) != info_.groundtruth.end();
}

TransformSet RecordingReader::read_transforms(const std::string& name) const {
  if (!has_groundtruth(name + ".yaml")) {
    throw Error((root_ / detail::kRecordingFile).string() + ": no ground truth '" + name + ".yaml' (field 'groundtruth')");
  }
  const fs::path file = root_ / detail::kGroundTruthFolder / (name + ".yaml");
  const std::string source = file.string();
  const YAML::Node root = detail::parse_yaml(detail::read_file(file), source);
  Fields f(root, source);
  TransformSet out;
  for (const auto& kv : root) {
    const std::string key = kv.first.Scalar();
    std::vector<double> m = f.numbers(key, 16);
    if (m[12] != 0 || m[13] != 0 || m[14] != 0 || m[15] != 1) f.fail(key, "the last row of a rigid transform must be [0, 0, 0, 1]");
    std::copy(m.begin(), m.end(), out[key].begin());
  }
  return out;
}

GroundTruthTable RecordingReader::read_groundtruth(const std::string& name) const {
  if (!has_groundtruth(name + ".csv")) {
    throw Error((root_ / detail::kRecordingFile).string() + ": no ground truth table '" + name + ".csv' (field 'groundtruth')");
  }
  const fs::path file = root_ / detail::kGroundTruthFolder / (name + ".csv");
  const std::string source = file.string();
  const std::string text = detail::read_file(file);
  GroundTruthTable table;
  detail::for_each_line(text, [&](std::size_t line_no, std::string_view line) {
    auto fields = detail::split_fields(line, ',');
    if (line_no == 1) {
      if (line.front() != '#' || fields.size() < 2) throw_at(source, 1, "expected a header '#timestamp [ns],NAME,...'");
      for (std::size_t i = 1; i < fields.size(); ++i) table.columns.emplace_back(fields[i]);
      return;
    }
    if (fields.size() != table.columns.size() + 1) {
      throw_at(source, line_no, "expected " + std::to_string(table.columns.size() + 1) + " fields, got " + std::to_string(fields.size()));
    }
    Timestamp t = 0;
    if (!detail::parse_int64(fields[0], t) || t < 0) throw_at(source, line_no, "timestamp '" + std::string(fields[0]) + "' is not a non-negative integer");
    if (!table.timestamps.empty() && t <= table.timestamps.back()) throw_at(source, line_no, "timestamp is not after the previous row's");
    table.timestamps.push_back(t);
    for (std::size_t i = 1; i < fields.size(); ++i) {
      double v = 0;
      if (!detail::parse_double(fields[i], v)) {
        throw_at(source, line_no, "column '" + table.columns[i - 1] + "': '" + std::string(fields[i]) + "' is not a finite number");
      }
      table.values.push_back(v);
    }
  });
  if (table.columns.empty()) throw_at(source, 1, "expected a header '#timestamp [ns],NAME,...'");
  return table;
}

std::optional<Timestamp> neutral_hold_end(const RecordingReader& reader) {
  const auto& metadata = reader.info().metadata;
  const auto it = metadata.find("neutral_hold_end_ns");
  if (it == metadata.end()) return std::nullopt;
  const std::string& text = it->second;
  Timestamp end = 0;
  const auto [rest, error] = std::from_chars(text.data(), text.data() + text.size(), end);
  if (text.empty() || error != std::errc() || rest != text.data() + text.size()) {
    throw Error((reader.root() / "hmdtrack.yaml").string() + ": metadata 'neutral_hold_end_ns' must be an integer "
                "timestamp in nanoseconds, got '" + text + "'");
  }
  return end;
}

}  // namespace hmdtrack
