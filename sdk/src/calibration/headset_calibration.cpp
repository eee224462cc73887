// SPDX-License-Identifier: Apache-2.0
#include "hmdtrack/headset_calibration.hpp"

#include <cmath>

#include "hmdtrack/error.hpp"
#include "util/files.hpp"
#include "util/yaml_fields.hpp"

namespace hmdtrack {

namespace {

constexpr const char* kFormat = "hmdtrack-headset-calibration";

Flip flip_from(const detail::Fields& f, const std::string& name) {
  if (name == "none") return Flip::none;
  if (name == "horizontal") return Flip::horizontal;
  if (name == "vertical") return Flip::vertical;
  if (name == "both") return Flip::both;
  f.fail("flip", "expected none, horizontal, vertical or both, got '" + name + "'");
}

}  // namespace

HeadsetCalibration HeadsetCalibration::load(const std::filesystem::path& path) {
  const std::string source = path.string();
  detail::Fields f(detail::parse_yaml(detail::read_file(path), source), source);
  if (f.string("format") != kFormat) f.fail("format", std::string("expected '") + kFormat + "'");
  if (f.integer("version") != 1) f.fail("version", "expected 1");
  HeadsetCalibration cal;
  cal.headset_id = f.optional_string("headset_id").value_or("");
  cal.method = f.optional_string("method").value_or("");
  const detail::Fields cams = f.map("cameras");
  if (!cams.node().IsMap() || cams.node().size() == 0) f.fail("cameras", "expected a mapping of headset cameras");
  for (const auto& item : cams.node()) {
    const std::string name = item.first.as<std::string>();
    const auto role = role_from_string(name);
    if (!role || *role == CameraRole::rig) cams.fail(name, "not a headset camera role (mouth, eye_left, eye_right)");
    const detail::Fields c = cams.map(name);
    CameraCalibration cam;
    cam.role = *role;
    const std::vector<double> res = c.numbers("resolution", 2);
    if (!(res[0] >= 1 && res[1] >= 1 && res[0] <= 65535 && res[1] <= 65535)) c.fail("resolution", "expected an image size");
    cam.width = static_cast<int>(res[0]);
    cam.height = static_cast<int>(res[1]);
    const std::vector<double> k = c.numbers("intrinsics", 4);
    if (!(k[0] > 0 && k[1] > 0)) c.fail("intrinsics", "focal lengths must be positive");
    std::copy(k.begin(), k.end(), cam.intrinsics.begin());
    if (c.has("distortion_coefficients")) cam.distortion = c.numbers("distortion_coefficients");
    const std::vector<double> T = c.numbers("T_head_cam", 16);
    for (double v : T) {
      if (!std::isfinite(v)) c.fail("T_head_cam", "numbers must be finite");
    }
    if (T[12] != 0 || T[13] != 0 || T[14] != 0 || T[15] != 1) c.fail("T_head_cam", "the last row must be 0 0 0 1");
    // A rotation: its rows orthonormal (R Rᵀ = I within 1e-6, as the calibration tool's own reader checks) and
    // its determinant positive (no mirror).
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) {
        double dot = 0;
        for (int m = 0; m < 3; ++m) dot += T[static_cast<std::size_t>(4 * i + m)] * T[static_cast<std::size_t>(4 * j + m)];
        if (std::abs(dot - (i == j ? 1.0 : 0.0)) > 1e-6) {
          c.fail("T_head_cam", "not a rigid transform: the rotation part must be orthonormal");
        }
      }
    }
    const double det = T[0] * (T[5] * T[10] - T[6] * T[9]) - T[1] * (T[4] * T[10] - T[6] * T[8]) +
                       T[2] * (T[4] * T[9] - T[5] * T[8]);
    if (det < 0) c.fail("T_head_cam", "not a rigid transform: the rotation part is a mirror (determinant -1)");
    std::copy(T.begin(), T.end(), cam.T_head_cam.begin());
    const detail::Fields crop = c.map("crop");
    CropBox& b = cam.crop;
    b.x = static_cast<int>(crop.integer("x"));
    b.y = static_cast<int>(crop.integer("y"));
    b.width = static_cast<int>(crop.integer("width"));
    b.height = static_cast<int>(crop.integer("height"));
    b.image_width = cam.width;
    b.image_height = cam.height;
    if (b.width < 1 || b.height < 1 || b.x < 0 || b.y < 0 || b.x + b.width > cam.width || b.y + b.height > cam.height) {
      c.fail("crop", "box " + std::to_string(b.x) + "," + std::to_string(b.y) + " " + std::to_string(b.width) + "x" +
                         std::to_string(b.height) + " does not lie inside the " + std::to_string(cam.width) + "x" +
                         std::to_string(cam.height) + " image");
    }
    const double rot = crop.has("rotation_deg") ? crop.number("rotation_deg") : 0.0;
    if (rot != 0 && rot != 90 && rot != 180 && rot != 270) crop.fail("rotation_deg", "expected 0, 90, 180 or 270");
    b.rotation_deg = static_cast<int>(rot);
    b.flip = flip_from(crop, crop.optional_string("flip").value_or("none"));
    cal.cameras[*role] = cam;
  }
  return cal;
}

std::map<CameraRole, CropBox> HeadsetCalibration::crops() const {
  std::map<CameraRole, CropBox> out;
  for (const auto& [role, cam] : cameras) out[role] = cam.crop;
  return out;
}

}  // namespace hmdtrack
