// SPDX-License-Identifier: Apache-2.0
#include <algorithm>
#include <set>

#include "hmdtrack/error.hpp"
#include "hmdtrack/model_package.hpp"
#include "infer/npy.hpp"
#include "util/files.hpp"
#include "util/yaml_fields.hpp"

namespace fs = std::filesystem;

namespace hmdtrack {
namespace {

using detail::Fields;

constexpr const char* kManifestFile = "manifest.json";
constexpr const char* kFormatName = "hmdtrack-model-package";

PackageFile parse_file(const Fields& f, const std::string& key) {
  Fields m = f.map(key);
  PackageFile file;
  file.file = m.string("file");
  if (!detail::is_plain_filename(file.file)) m.fail("file", "'" + file.file + "' must be a plain file name inside the package");
  file.sha256 = m.string("sha256");
  const bool hex = file.sha256.size() == 64 &&
                   std::all_of(file.sha256.begin(), file.sha256.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
  if (!hex) m.fail("sha256", "expected 64 lowercase hex digits");
  return file;
}

void verify(const fs::path& root, const PackageFile& file, const std::string& manifest) {
  const fs::path path = root / file.file;
  if (!fs::is_regular_file(path)) throw Error(manifest + ": lists '" + file.file + "' but " + path.string() + " does not exist");
  const std::string actual = detail::sha256_file(path);
  if (actual != file.sha256) {
    throw Error(path.string() + ": sha256 is " + actual + ", " + manifest + " expects " + file.sha256 +
                " (the file was changed or damaged; re-export the package or update the manifest)");
  }
}

SessionIO parse_session(const Fields& s, std::set<std::string> names) {
  SessionIO io;
  auto fresh = [&names](const Fields& where, const std::string& key) {
    std::string name = where.string(key);
    if (name.empty() || !names.insert(name).second) {
      where.fail(key, "'" + name + "': graph names must be non-empty and distinct from each other and the inputs'");
    }
    return name;
  };
  io.frames = fresh(s, "frames");
  Fields per_role = s.map("inputs");
  for (CameraRole role : kHeadsetRoles) {
    Fields r = per_role.map(std::string(to_string(role)));
    const auto i = static_cast<std::size_t>(role);
    io.mean[i] = fresh(r, "mean");
    io.square[i] = fresh(r, "square");
    io.transformed[i] = fresh(r, "transformed");
  }
  if (s.has("reference")) {
    Fields ref = s.map("reference");
    io.reference_weight = fresh(ref, "weight");
    const auto listed = ref.scalar_map("inputs");
    if (listed.empty()) ref.fail("inputs", "expected the graph input of at least one camera's reference");
    Fields inputs = ref.map("inputs");
    for (const auto& [key, value] : listed) {
      const std::optional<CameraRole> role = role_from_string(key);
      if (!role || static_cast<std::size_t>(*role) >= kHeadsetRoles.size()) {
        inputs.fail(key, "not a headset camera (expected mouth, eye_left or eye_right)");
      }
      io.reference[static_cast<std::size_t>(*role)] = fresh(inputs, key);
    }
  }
  return io;
}

}  // namespace

ModelManifest parse_manifest(const std::string& text, const std::string& source) {
  Fields f(detail::parse_yaml(text, source), source);
  ModelManifest m;
  const std::string format = f.string("format");
  if (format != kFormatName) f.fail("format", std::string("expected '") + kFormatName + "', got '" + format + "'");
  m.format_version = static_cast<int>(f.integer("format_version"));
  if (m.format_version != ModelManifest::kFormatVersion) {
    f.fail("format_version", "this hmdtrack reads version " + std::to_string(ModelManifest::kFormatVersion) + ", the package has " +
                                 std::to_string(m.format_version) + " (use a matching hmdtrack or re-export the package)");
  }
  m.name = f.string("name");
  m.trained = f.boolean("trained");
  m.description = f.optional_string("description").value_or("");

  Fields enc = f.map("encoder");
  m.encoder = parse_file(f, "encoder");
  if (f.has("encoder_int8")) m.encoder_int8 = parse_file(f, "encoder_int8");
  Fields outputs = enc.map("outputs");
  m.mu_output = outputs.string("mu");
  m.log_sigma_output = outputs.string("log_sigma");

  Fields latent = f.map("latent");
  m.y_dim = static_cast<int>(latent.integer("y"));
  m.z_dim = static_cast<int>(latent.integer("z"));
  if (m.y_dim < 1 || m.y_dim > 65536) latent.fail("y", "expected 1..65536");
  if (m.z_dim < 1 || m.z_dim > 65536) latent.fail("z", "expected 1..65536");

  std::vector<Fields> inputs = f.list_of_maps("inputs");
  if (inputs.size() != kHeadsetRoles.size()) f.fail("inputs", "expected one input per camera role (mouth, eye_left, eye_right), got " + std::to_string(inputs.size()));
  m.inputs.resize(kHeadsetRoles.size());
  std::set<CameraRole> seen;
  std::set<std::string> names;
  for (const Fields& in : inputs) {
    ModelInput input;
    const std::string role = in.string("role");
    auto parsed = role_from_string(role);
    if (!parsed || *parsed == CameraRole::rig) in.fail("role", "expected mouth, eye_left or eye_right, got '" + role + "'");
    if (!seen.insert(*parsed).second) in.fail("role", "'" + role + "' appears twice");
    input.role = *parsed;
    input.name = in.string("name");
    if (input.name.empty() || !names.insert(input.name).second) in.fail("name", "input names must be non-empty and distinct");
    input.width = static_cast<int>(in.integer("width"));
    input.height = static_cast<int>(in.integer("height"));
    if (input.width < 1 || input.width > 4096) in.fail("width", "expected 1..4096");
    if (input.height < 1 || input.height > 4096) in.fail("height", "expected 1..4096");
    Fields norm = in.map("normalization");
    input.normalization.mean = norm.number("mean");
    input.normalization.std = norm.number("std");
    if (!(input.normalization.std > 0)) norm.fail("std", "expected a number above 0");
    m.inputs[static_cast<std::size_t>(input.role)] = input;
  }

  Fields reg = f.map("regressor");
  m.regressor_A = parse_file(reg, "A");
  m.regressor_b = parse_file(reg, "b");
  if (f.has("session")) {
    std::set<std::string> taken = names;  // the session's names may not be the images' or the outputs'
    taken.insert(m.mu_output);
    taken.insert(m.log_sigma_output);
    m.session = parse_session(f.map("session"), std::move(taken));
  }
  return m;
}

ModelPackage ModelPackage::load(const fs::path& root) {
  if (!fs::is_directory(root)) throw Error(root.string() + ": not a folder (expected a model package, see docs/model-package.md)");
  const fs::path manifest_path = root / kManifestFile;
  const std::string source = manifest_path.string();
  if (!fs::is_regular_file(manifest_path)) throw Error(source + ": missing (a model package needs its manifest)");
  ModelPackage package;
  package.root_ = root;
  package.manifest_ = parse_manifest(detail::read_file(manifest_path), source);
  const ModelManifest& m = package.manifest_;
  verify(root, m.encoder, source);
  if (m.encoder_int8) verify(root, *m.encoder_int8, source);
  verify(root, m.regressor_A, source);
  verify(root, m.regressor_b, source);

  detail::NpyArray A = detail::read_npy(root / m.regressor_A.file);
  if (A.shape != std::vector<std::int64_t>{m.z_dim, m.y_dim}) {
    throw Error((root / m.regressor_A.file).string() + ": shape must be [z, y] = [" + std::to_string(m.z_dim) + ", " +
                std::to_string(m.y_dim) + "] as manifest.json's 'latent' says");
  }
  detail::NpyArray b = detail::read_npy(root / m.regressor_b.file);
  if (b.shape != std::vector<std::int64_t>{m.z_dim}) {
    throw Error((root / m.regressor_b.file).string() + ": shape must be [" + std::to_string(m.z_dim) + "] (latent.z)");
  }
  package.A_ = std::move(A.data);
  package.b_ = std::move(b.data);
  return package;
}

fs::path ModelPackage::encoder_path(bool int8) const {
  if (!int8) return root_ / manifest_.encoder.file;
  if (!manifest_.encoder_int8) throw Error((root_ / kManifestFile).string() + ": the package has no int8 encoder (field 'encoder_int8')");
  return root_ / manifest_.encoder_int8->file;
}

}  // namespace hmdtrack
