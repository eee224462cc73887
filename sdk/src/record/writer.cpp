// SPDX-License-Identifier: Apache-2.0
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <charconv>
#include <exception>
#include <fstream>
#include <optional>

#include "hmdtrack/error.hpp"
#include "hmdtrack/recording.hpp"
#include "record/layout.hpp"
#include "util/files.hpp"

namespace fs = std::filesystem;

namespace hmdtrack {
namespace {

// Whole or not at all: the text goes to a file beside `path`, renamed over it once written (rename(2) is atomic),
// so that a writer killed half-way never leaves a truncated hmdtrack.yaml that a reader would take for a whole one.
void write_text(const fs::path& path, const std::string& text) {
  fs::path partial = path;
  partial += ".partial";
  std::ofstream out(partial, std::ios::binary | std::ios::trunc);
  out << text;
  out.close();
  if (!out) {
    std::error_code ignored;
    fs::remove(partial, ignored);
    throw Error(path.string() + ": cannot write");
  }
  std::error_code ec;
  fs::rename(partial, path, ec);
  if (ec) throw Error(path.string() + ": cannot write (" + ec.message() + ")");
}

std::string shortest(double v) {
  char buffer[32];
  auto [end, ec] = std::to_chars(buffer, buffer + sizeof buffer, v);
  std::string text(buffer, end);
  // YAML 1.1 readers (PyYAML, which Kalibr's and the EuRoC tools read sensor.yaml with) take a number with an
  // exponent for a float only when its mantissa has a dot: 4e-04 is a string to them, 4.0e-04 a float.
  const auto exponent = text.find('e');
  if (exponent != std::string::npos && text.find('.') == std::string::npos) text.insert(exponent, ".0");
  return text;
}

// Numbers as their shortest exact text (86.4, not 86.400000000000006).
template <typename Range>
std::vector<std::string> shortest_all(const Range& values) {
  std::vector<std::string> out;
  for (double v : values) out.push_back(shortest(v));
  return out;
}

std::string sensor_yaml(const CameraInfo& cam) {
  YAML::Emitter e;
  e << YAML::Comment("hmdtrack camera (EuRoC sensor.yaml layout)");
  e << YAML::BeginMap;
  e << YAML::Key << "sensor_type" << YAML::Value << "camera";
  e << YAML::Key << "role" << YAML::Value << std::string(to_string(cam.role));
  e << YAML::Key << "T_BS" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "cols" << YAML::Value << 4 << YAML::Key << "rows" << YAML::Value << 4;
  e << YAML::Key << "data" << YAML::Value << YAML::Flow << shortest_all(cam.T_BS);
  e << YAML::EndMap;
  e << YAML::Key << "rate_hz" << YAML::Value << shortest(cam.rate_hz);
  e << YAML::Key << "resolution" << YAML::Value << YAML::Flow << std::vector<int>{cam.width, cam.height};
  e << YAML::Key << "pixel_format" << YAML::Value << std::string(to_string(cam.format));
  e << YAML::Key << "camera_model" << YAML::Value << cam.camera_model;
  e << YAML::Key << "intrinsics" << YAML::Value << YAML::Flow << shortest_all(cam.intrinsics);
  e << YAML::Key << "distortion_model" << YAML::Value << cam.distortion_model;
  e << YAML::Key << "distortion_coefficients" << YAML::Value << YAML::Flow << shortest_all(cam.distortion);
  e << YAML::EndMap;
  return std::string(e.c_str()) + "\n";
}

std::string recording_yaml(const RecordingInfo& info) {
  YAML::Emitter e;
  e << YAML::BeginMap;
  e << YAML::Key << "format_version" << YAML::Value << detail::kRecordingFormatVersion;
  e << YAML::Key << "domain" << YAML::Value << info.domain;
  e << YAML::Key << "headset_id" << YAML::Value << info.headset_id;
  e << YAML::Key << "groundtruth" << YAML::Value << YAML::Flow << info.groundtruth;
  e << YAML::Key << "metadata" << YAML::Value << YAML::BeginMap;
  for (const auto& [k, v] : info.metadata) e << YAML::Key << k << YAML::Value << YAML::DoubleQuoted << v;
  e << YAML::EndMap << YAML::EndMap;
  return std::string(e.c_str()) + "\n";
}

}  // namespace

struct RecordingWriter::Impl {
  struct Camera {
    CameraInfo info;
    fs::path folder;
    std::ofstream csv;
    std::optional<Timestamp> last;
  };
  fs::path root;
  RecordingInfo info;
  std::vector<Camera> cameras;
  int exceptions_in_flight = std::uncaught_exceptions();  // at construction: more at destruction = unwinding
  // zlib level 1 with run-length matching: for noisy camera images this is both the fastest and
  // about the smallest of the settings (measured: 4 ms and 81 KB for a 400x400 IR frame, against
  // 14 ms and 88 KB at level 6, docs/performance.md).
  std::vector<int> png_params{cv::IMWRITE_PNG_COMPRESSION, 1, cv::IMWRITE_PNG_STRATEGY, cv::IMWRITE_PNG_STRATEGY_RLE};
  bool closed = false;

  void check_open() const {
    if (closed) throw Error(root.string() + ": recording writer is already closed");
  }
  void list_groundtruth(const std::string& file) {
    auto& list = info.groundtruth;
    if (std::find(list.begin(), list.end(), file) == list.end()) list.push_back(file);
  }
};

RecordingWriter::RecordingWriter(const fs::path& root, RecordingInfo info) : impl_(std::make_unique<Impl>()) {
  if (info.domain != "real" && info.domain != "synthetic") {
    throw Error("RecordingWriter: domain must be 'real' or 'synthetic', got '" + info.domain + "'");
  }
  if (fs::exists(root / detail::kRecordingFile)) {
    throw Error(root.string() + ": already holds a recording; refusing to overwrite it");
  }
  if (fs::exists(root / detail::kBodyFolder)) {
    throw Error(root.string() + ": already holds an unfinished recording (" + detail::kBodyFolder + "/ without " +
                detail::kRecordingFile + ": a writer that failed or was interrupted); refusing to overwrite it: "
                "remove it first");
  }
  fs::create_directories(root / detail::kBodyFolder);
  impl_->root = root;
  impl_->info = std::move(info);
  impl_->info.groundtruth.clear();
}

RecordingWriter::~RecordingWriter() {
  if (impl_ && std::uncaught_exceptions() > impl_->exceptions_in_flight) {
    abandon();  // destroyed by an exception: the recording is not whole, and no hmdtrack.yaml says it is
    return;
  }
  try {
    close();
  } catch (...) {
    // A destructor cannot report; close() explicitly to see errors.
  }
}

std::size_t RecordingWriter::add_camera(CameraInfo camera) {
  impl_->check_open();
  if (camera.width < 1 || camera.height < 1 || camera.width > detail::kMaxImageSide || camera.height > detail::kMaxImageSide) {
    throw Error("RecordingWriter::add_camera: resolution " + std::to_string(camera.width) + "x" + std::to_string(camera.height) + " is out of range");
  }
  if (!(camera.rate_hz > 0)) throw Error("RecordingWriter::add_camera: rate_hz must be above 0");
  if (camera.format == PixelFormat::yuyv) {
    throw Error("RecordingWriter::add_camera: recordings hold gray8 or gray16 images (record a YUYV camera's Y plane)");
  }
  for (const auto& c : impl_->cameras) {
    if (camera.role != CameraRole::rig && c.info.role == camera.role) throw Error("RecordingWriter::add_camera: role '" + std::string(to_string(camera.role)) + "' is already taken");
  }
  const std::size_t index = impl_->cameras.size();
  camera.name = "cam" + std::to_string(index);
  Impl::Camera cam;
  cam.folder = impl_->root / detail::kBodyFolder / camera.name;
  fs::create_directories(cam.folder / detail::kDataFolder);
  write_text(cam.folder / detail::kSensorFile, sensor_yaml(camera));
  cam.csv.open(cam.folder / detail::kDataCsv, std::ios::binary | std::ios::trunc);
  if (!cam.csv) throw Error((cam.folder / detail::kDataCsv).string() + ": cannot write");
  cam.csv << detail::kDataCsvHeader << "\n";
  cam.info = std::move(camera);
  impl_->cameras.push_back(std::move(cam));
  return index;
}

void RecordingWriter::write_frame(std::size_t camera, Timestamp timestamp, const ImageView& image) {
  impl_->check_open();
  if (camera >= impl_->cameras.size()) throw Error("RecordingWriter::write_frame: no camera " + std::to_string(camera));
  Impl::Camera& cam = impl_->cameras[camera];
  if (!follows(camera, timestamp)) {
    throw Error("RecordingWriter::write_frame: " + cam.info.name + ": timestamp " + std::to_string(timestamp) +
                " is not after the previous frame's");
  }
  if (image.width != cam.info.width || image.height != cam.info.height || image.format != cam.info.format) {
    throw Error("RecordingWriter::write_frame: " + cam.info.name + ": image is " + std::to_string(image.width) + "x" +
                std::to_string(image.height) + " " + std::string(to_string(image.format)) + ", expected " +
                std::to_string(cam.info.width) + "x" + std::to_string(cam.info.height) + " " + std::string(to_string(cam.info.format)));
  }
  const int type = image.format == PixelFormat::gray16 ? CV_16UC1 : CV_8UC1;
  const cv::Mat mat(image.height, image.width, type, const_cast<std::uint8_t*>(image.data), static_cast<std::size_t>(image.stride));
  const std::string filename = std::to_string(timestamp) + ".png";
  const fs::path path = cam.folder / detail::kDataFolder / filename;
  if (!cv::imwrite(path.string(), mat, impl_->png_params)) throw Error(path.string() + ": cannot write PNG");
  cam.csv << timestamp << "," << filename << "\n";
  if (!cam.csv) throw Error((cam.folder / detail::kDataCsv).string() + ": write failed");
  cam.last = timestamp;
}

bool RecordingWriter::follows(std::size_t camera, Timestamp timestamp) const {
  if (camera >= impl_->cameras.size()) throw Error("RecordingWriter::follows: no camera " + std::to_string(camera));
  const std::optional<Timestamp>& last = impl_->cameras[camera].last;
  return timestamp >= 0 && (!last || timestamp > *last);
}

void RecordingWriter::set_metadata(const std::string& key, const std::string& value) {
  impl_->check_open();
  impl_->info.metadata[key] = value;
}

void RecordingWriter::write_groundtruth(const std::string& name, const GroundTruthTable& table) {
  impl_->check_open();
  if (!detail::is_plain_filename(name + ".csv")) throw Error("RecordingWriter::write_groundtruth: '" + name + "' is not a plain table name");
  if (table.columns.empty() || table.values.size() != table.timestamps.size() * table.columns.size()) {
    throw Error("RecordingWriter::write_groundtruth: " + name + ": expected " + std::to_string(table.columns.size()) +
                " values per row and at least one column");
  }
  const fs::path folder = impl_->root / detail::kGroundTruthFolder;
  fs::create_directories(folder);
  std::string text = "#timestamp [ns]";
  for (const auto& c : table.columns) text += "," + c;
  text += "\n";
  const std::size_t n = table.columns.size();
  for (std::size_t r = 0; r < table.timestamps.size(); ++r) {
    if (r > 0 && table.timestamps[r] <= table.timestamps[r - 1]) {
      throw Error("RecordingWriter::write_groundtruth: " + name + ": row " + std::to_string(r) + ": timestamps must increase");
    }
    text += std::to_string(table.timestamps[r]);
    for (std::size_t c = 0; c < n; ++c) text += "," + shortest(table.values[r * n + c]);
    text += "\n";
  }
  write_text(folder / (name + ".csv"), text);
  impl_->list_groundtruth(name + ".csv");
}

void RecordingWriter::write_transforms(const std::string& name, const TransformSet& transforms) {
  impl_->check_open();
  if (!detail::is_plain_filename(name + ".yaml")) throw Error("RecordingWriter::write_transforms: '" + name + "' is not a plain name");
  YAML::Emitter e;
  e << YAML::Comment(name + ": 4x4 row-major, metres; T_A_B maps points from frame B to frame A");
  e << YAML::BeginMap;
  for (const auto& [key, m] : transforms) e << YAML::Key << key << YAML::Value << YAML::Flow << shortest_all(m);
  e << YAML::EndMap;
  const fs::path folder = impl_->root / detail::kGroundTruthFolder;
  fs::create_directories(folder);
  write_text(folder / (name + ".yaml"), std::string(e.c_str()) + "\n");
  impl_->list_groundtruth(name + ".yaml");
}

void RecordingWriter::abandon() {
  if (!impl_ || impl_->closed) return;
  impl_->closed = true;
  for (auto& cam : impl_->cameras) cam.csv.close();
}

void RecordingWriter::close() {
  if (!impl_ || impl_->closed) return;
  impl_->closed = true;
  for (auto& cam : impl_->cameras) {
    cam.csv.close();
    if (!cam.csv) throw Error((cam.folder / detail::kDataCsv).string() + ": write failed");
  }
  // hmdtrack.yaml last: a recording whose writer died half-way has no description and is refused.
  write_text(impl_->root / detail::kRecordingFile, recording_yaml(impl_->info));
}

}  // namespace hmdtrack
