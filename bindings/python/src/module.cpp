// SPDX-License-Identifier: Apache-2.0
// hmdtrack._core: the C++ core for Python. Arrays cross as numpy arrays; the GIL is released while
// the core works (decoding, inference), and nothing touches Python objects while it is released.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/filesystem.h>
#include <nanobind/stl/map.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <mutex>

#include "hmdtrack/hmdtrack.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using namespace hmdtrack;

namespace {

CameraRole role_arg(const std::string& name) {
  auto role = role_from_string(name);
  if (!role) throw Error("unknown camera role '" + name + "' (expected mouth, eye_left, eye_right or rig)");
  return *role;
}

CameraRole headset_role_arg(const std::string& name) {
  const CameraRole role = role_arg(name);
  if (role == CameraRole::rig) throw Error("expected a headset camera role (mouth, eye_left or eye_right), got 'rig'");
  return role;
}

PixelFormat format_arg(const std::string& name) {
  auto format = pixel_format_from_string(name);
  if (!format) throw Error("unknown pixel format '" + name + "' (expected gray8, gray16 or yuyv)");
  return *format;
}

/// A numpy array that owns `values` (moved, not copied).
template <typename T>
nb::ndarray<nb::numpy, T> to_numpy(std::vector<T>&& values, std::initializer_list<size_t> shape) {
  auto* owned = new std::vector<T>(std::move(values));
  nb::capsule owner(owned, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
  return nb::ndarray<nb::numpy, T>(owned->data(), shape, owner);
}

template <typename T>
nb::ndarray<nb::numpy, T> to_numpy(std::vector<T>&& values) {
  const size_t n = values.size();
  return to_numpy(std::move(values), {n});
}

using GrayArray = nb::ndarray<nb::ndim<2>, nb::device::cpu>;

ImageView view_of(const GrayArray& a) {
  ImageView v;
  if (a.dtype() == nb::dtype<std::uint8_t>()) {
    v.format = PixelFormat::gray8;
  } else if (a.dtype() == nb::dtype<std::uint16_t>()) {
    v.format = PixelFormat::gray16;
  } else {
    throw Error("image must be a 2-D uint8 (gray8) or uint16 (gray16) array");
  }
  const int bpp = bytes_per_pixel(v.format);
  if (a.stride(1) != 1) throw Error("image rows must be contiguous (use numpy.ascontiguousarray)");
  v.data = static_cast<const std::uint8_t*>(a.data());
  v.height = static_cast<int>(a.shape(0));
  v.width = static_cast<int>(a.shape(1));
  v.stride = static_cast<std::ptrdiff_t>(a.stride(0)) * bpp;
  return v;
}

nb::object image_to_numpy(Image&& img) {
  const size_t h = static_cast<size_t>(img.height()), w = static_cast<size_t>(img.width());
  if (img.format() == PixelFormat::gray16) {
    std::vector<std::uint16_t> px(h * w);
    std::memcpy(px.data(), img.data(), img.size_bytes());
    return nb::cast(to_numpy(std::move(px), {h, w}));
  }
  std::vector<std::uint8_t> px(img.data(), img.data() + img.size_bytes());
  return nb::cast(to_numpy(std::move(px), {h, w}));
}

nb::dict sync_stats_dict(const SyncStats& s) {
  nb::dict d;
  d["sets"] = s.sets;
  d["pushed"] = s.pushed;
  d["unmatched"] = s.unmatched;
  d["out_of_order"] = s.out_of_order;
  d["flushed"] = s.flushed;
  d["max_abs_skew_ns"] = s.max_abs_skew_ns;
  return d;
}

/// The cameras a package centres on a session reference taken during a neutral hold (empty: none).
std::vector<std::string> session_reference(const ModelManifest& m) {
  std::vector<std::string> roles;
  for (CameraRole role : kHeadsetRoles) {
    if (m.session && !m.session->reference[static_cast<size_t>(role)].empty()) roles.emplace_back(to_string(role));
  }
  return roles;
}

nb::dict input_dict(const ModelInput& in) {
  nb::dict d;
  d["role"] = std::string(to_string(in.role));
  d["name"] = in.name;
  d["width"] = in.width;
  d["height"] = in.height;
  d["mean"] = in.normalization.mean;
  d["std"] = in.normalization.std;
  return d;
}

std::map<CameraRole, CropBox> crops_arg(const std::map<std::string, std::array<int, 4>>& crops) {
  std::map<CameraRole, CropBox> out;
  for (const auto& [role, box] : crops) out[headset_role_arg(role)] = CropBox{box[0], box[1], box[2], box[3]};
  return out;
}

/// Crop boxes from `crops` or from a headset calibration file (not both).
std::map<CameraRole, CropBox> crops_or_calibration(const std::map<std::string, std::array<int, 4>>& crops,
                                                   const std::optional<std::filesystem::path>& calibration) {
  if (!calibration) return crops_arg(crops);
  if (!crops.empty()) throw Error("give crops or a calibration file, not both");
  return HeadsetCalibration::load(*calibration).crops();
}

/// A camera described by a dict of strings: role, width, height[, format, rate_hz].
SourceCamera camera_arg(const std::map<std::string, std::string>& c, const char* what) {
  auto field = [&](const char* k) -> const std::string& {
    auto it = c.find(k);
    if (it == c.end()) throw Error(std::string(what) + " camera: missing '" + k + "'");
    return it->second;
  };
  SourceCamera s;
  s.role = headset_role_arg(field("role"));
  s.width = std::stoi(field("width"));
  s.height = std::stoi(field("height"));
  s.format = c.count("format") ? format_arg(c.at("format")) : PixelFormat::gray8;
  s.rate_hz = c.count("rate_hz") ? std::stod(c.at("rate_hz")) : 90.0;
  return s;
}

/// V4L2 cameras described by dicts of strings: device, role, width, height[, format, rate_hz, exposure].
std::vector<V4l2Camera> v4l2_cameras_arg(const std::vector<std::map<std::string, std::string>>& cameras) {
  std::vector<V4l2Camera> cams;
  for (const auto& c : cameras) {
    const SourceCamera s = camera_arg(c, "v4l2");
    V4l2Camera v;
    auto device = c.find("device");
    if (device == c.end()) throw Error("v4l2 camera: missing 'device'");
    v.device = device->second;
    v.role = s.role;
    v.width = s.width;
    v.height = s.height;
    v.format = s.format;
    v.rate_hz = s.rate_hz;
    if (c.count("exposure")) v.exposure = std::stoi(c.at("exposure"));
    cams.push_back(v);
  }
  return cams;
}

/// A live tracker over `source` with the optional OSC and CSV sinks, made with the GIL released.
LiveTracker* make_live(std::unique_ptr<FrameSource> source, const std::filesystem::path& model,
                       const LiveTrackerOptions& options, const std::optional<std::pair<std::string, int>>& osc,
                       const std::optional<std::filesystem::path>& csv) {
  nb::gil_scoped_release release;
  auto t = std::make_unique<LiveTracker>(std::move(source), model, options);
  if (osc) t->add_sink(std::make_shared<OscSender>(osc->first, osc->second));
  if (csv) t->add_sink(std::make_shared<CsvSink>(*csv));
  return t.release();
}

using Tensor = nb::ndarray<const float, nb::device::cpu, nb::c_contig>;

// Numpy arrays lent to the pipeline (zero-copy push): the pipeline thread must not touch Python when
// it lets go of one (it would need the GIL, which the thread that stops the tracker may hold), so it
// only notes the array here; the references are dropped on the next call from Python.
struct LentArrays {
  std::mutex mutex;
  std::vector<PyObject*> done;
};
LentArrays& lent_arrays() {
  static LentArrays* lent = new LentArrays;  // never destroyed: the pipeline may still note one at exit
  return *lent;
}
void lent_release(void* object) {
  LentArrays& l = lent_arrays();
  std::lock_guard<std::mutex> lock(l.mutex);
  l.done.push_back(static_cast<PyObject*>(object));
}
void drop_lent_arrays() {  // with the GIL held
  std::vector<PyObject*> done;
  {
    LentArrays& l = lent_arrays();
    std::lock_guard<std::mutex> lock(l.mutex);
    done.swap(l.done);
  }
  for (PyObject* o : done) Py_DECREF(o);
}

}  // namespace

// Runs `f` (a stop) with the GIL released, then lets go of the arrays the pipeline returned meanwhile.
template <typename F>
static void without_gil_then_drop_lent(F&& f) {
  {
    nb::gil_scoped_release release;
    f();
  }
  drop_lent_arrays();
}

// Waits until `done()` (called with the GIL released, for at most `slice` each time) or `timeout_s` seconds, in
// slices so that Ctrl-C (a pending signal) ends the wait; lent arrays returned meanwhile are let go. True when done.
template <typename Done>
static bool wait_in_slices(double timeout_s, Done&& done) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (true) {
    bool ok;
    {
      nb::gil_scoped_release release;
      ok = done();
    }
    drop_lent_arrays();
    if (ok) return true;
    if (PyErr_CheckSignals() != 0) throw nb::python_error();
    if (std::chrono::steady_clock::now() >= deadline) return false;
  }
}

// The push source of a tracker or recorder made by push_source(), for `what` (the method's name).
static PushSource& pushed_source(FrameSource& source, const char* what) {
  auto* push = dynamic_cast<PushSource*>(&source);
  if (push == nullptr) throw Error(std::string(what) + ": its source is not a push source");
  return *push;
}

// One numpy image into a push source: lent zero-copy (the array kept alive until the pipeline lets go of it) or
// copied. The frame is checked against the declared camera by either push.
static bool push_array(PushSource& push, const std::string& role_name, nb::handle array, Timestamp device_ns,
                       Timestamp host_ns, bool copy, const char* what) {
  drop_lent_arrays();
  // Read-only arrays too (a camera driver's buffer, np.frombuffer): push only reads.
  nb::ndarray<nb::ro, nb::ndim<2>, nb::device::cpu> image;
  if (!nb::try_cast(array, image)) {
    throw Error(std::string(what) + ": " + role_name + ": image must be a 2-D numpy array (height, width), got " +
                nb::cast<std::string>(nb::repr(array.type())));
  }
  const CameraRole role = headset_role_arg(role_name);
  PixelFormat format = PixelFormat::gray8;
  if (image.dtype() == nb::dtype<std::uint16_t>()) format = PixelFormat::gray16;
  else if (image.dtype() != nb::dtype<std::uint8_t>()) throw Error(std::string(what) + ": image must be uint8 or uint16");
  if (image.stride(1) != 1) throw Error(std::string(what) + ": image rows must be contiguous");
  Frame f;
  f.role = role;
  f.format = format;
  f.width = static_cast<int>(image.shape(1));
  f.height = static_cast<int>(image.shape(0));
  f.stride = static_cast<int>(image.stride(0)) * bytes_per_pixel(format);
  f.data = static_cast<const std::uint8_t*>(image.data());
  f.device_ns = device_ns;
  f.host_ns = host_ns;
  if (copy) {
    nb::gil_scoped_release release;
    return push.push(f);
  }
  PyObject* owner = array.ptr();  // the numpy array lives until the pipeline lets go
  Py_INCREF(owner);
  nb::gil_scoped_release release;
  return push.push_lent(f, &lent_release, owner);
}

// Recorder options and description from the Python keywords.
static RecorderOptions recorder_options(std::size_t buffers, bool lossless, std::optional<double> neutral_hold_s,
                                        const std::optional<std::filesystem::path>& calibration) {
  RecorderOptions o;
  o.buffers = buffers;
  o.lossless = lossless;
  if (neutral_hold_s) {
    if (!(*neutral_hold_s > 0) || !(*neutral_hold_s < 9e9)) {
      throw Error("Recorder: a neutral hold lasts a positive time, got " + std::to_string(*neutral_hold_s) + " s");
    }
    o.neutral_hold = std::chrono::nanoseconds(static_cast<std::int64_t>(std::llround(*neutral_hold_s * 1e9)));
  }
  if (calibration) o.calibration = HeadsetCalibration::load(*calibration);
  return o;
}

// A recording's headset cameras as a calibration, so that a copy of it keeps their intrinsics, distortion and pose.
static HeadsetCalibration calibration_of(const RecordingReader& reader) {
  HeadsetCalibration c;
  c.headset_id = reader.info().headset_id;
  for (const CameraInfo& cam : reader.cameras()) {
    if (cam.role == CameraRole::rig) continue;
    CameraCalibration k;
    k.role = cam.role;
    k.width = cam.width;
    k.height = cam.height;
    k.intrinsics = cam.intrinsics;
    k.distortion = cam.distortion;
    k.T_head_cam = cam.T_BS;
    c.cameras[cam.role] = k;
  }
  return c;
}

static RecordingInfo recording_info(const std::string& domain, const std::string& headset_id,
                                    const std::map<std::string, std::string>& metadata) {
  RecordingInfo info;
  info.domain = domain;
  info.headset_id = headset_id;
  info.metadata = metadata;
  return info;
}

static Recorder* make_recorder(std::unique_ptr<FrameSource> source, const std::filesystem::path& out, RecordingInfo info,
                               RecorderOptions options) {
  nb::gil_scoped_release release;
  return new Recorder(std::move(source), out, std::move(info), std::move(options));
}

NB_MODULE(_core, m) {
  m.doc() = "hmdtrack's C++ core: recordings, sync, preprocessing, ONNX Runtime encoder, tracker.";
  nb::exception<Error>(m, "Error", PyExc_ValueError);

  m.def("version", &hmdtrack::version, "Version of the hmdtrack core.");
  m.def("onnxruntime_version", &onnxruntime_version, "Version of the ONNX Runtime library loaded.");
  m.def("tolerance_for_rate", &Synchronizer::tolerance_for_rate, "rate_hz"_a, "Half the frame period in ns.");

  nb::class_<CameraInfo>(m, "CameraInfo", "What mav0/camN/sensor.yaml says about one camera.")
      .def(nb::init<>())
      .def_rw("name", &CameraInfo::name)
      .def_prop_rw("role", [](const CameraInfo& c) { return std::string(to_string(c.role)); },
                   [](CameraInfo& c, const std::string& r) { c.role = role_arg(r); })
      .def_rw("width", &CameraInfo::width)
      .def_rw("height", &CameraInfo::height)
      .def_prop_rw("pixel_format", [](const CameraInfo& c) { return std::string(to_string(c.format)); },
                   [](CameraInfo& c, const std::string& f) { c.format = format_arg(f); })
      .def_rw("rate_hz", &CameraInfo::rate_hz)
      .def_rw("camera_model", &CameraInfo::camera_model)
      .def_rw("intrinsics", &CameraInfo::intrinsics, "fu, fv, cu, cv in pixels")
      .def_rw("distortion_model", &CameraInfo::distortion_model)
      .def_rw("distortion", &CameraInfo::distortion)
      .def_rw("T_BS", &CameraInfo::T_BS, "4x4 row-major, body <- sensor")
      .def("__repr__", [](const CameraInfo& c) {
        return "CameraInfo(" + c.name + ", role=" + std::string(to_string(c.role)) + ", " + std::to_string(c.width) + "x" +
               std::to_string(c.height) + " " + std::string(to_string(c.format)) + " @ " + std::to_string(c.rate_hz) + " Hz)";
      });

  nb::class_<RecordingInfo>(m, "RecordingInfo", "What hmdtrack.yaml says about a recording.")
      .def(nb::init<>())
      .def_rw("format_version", &RecordingInfo::format_version)
      .def_rw("domain", &RecordingInfo::domain)
      .def_rw("headset_id", &RecordingInfo::headset_id)
      .def_rw("groundtruth", &RecordingInfo::groundtruth)
      .def_rw("metadata", &RecordingInfo::metadata);

  nb::class_<RecordingReader>(m, "RecordingReader", "Reads and validates a recording (docs/recording-format.md).")
      .def(nb::init<const std::filesystem::path&>(), "root"_a, nb::call_guard<nb::gil_scoped_release>())
      .def_prop_ro("root", &RecordingReader::root)
      .def_prop_ro("info", &RecordingReader::info)
      .def_prop_ro("cameras", &RecordingReader::cameras)
      .def_prop_ro("neutral_hold_end", [](const RecordingReader& r) { return neutral_hold_end(r); },
                   "the instant (ns) before which the session holds the face at rest (metadata neutral_hold_end_ns), "
                   "or None")
      .def("camera_for_role", [](const RecordingReader& r, const std::string& role) { return r.camera_for_role(role_arg(role)); }, "role"_a)
      .def("frame_count", [](const RecordingReader& r, std::size_t cam) { return r.frames(cam).size(); }, "camera"_a)
      .def("timestamps", [](const RecordingReader& r, std::size_t cam) {
            std::vector<std::int64_t> ts;
            for (const auto& f : r.frames(cam)) ts.push_back(f.timestamp);
            return to_numpy(std::move(ts));
          }, "camera"_a, "Timestamps (ns) of a camera's frames, as int64.")
      .def("image_path", &RecordingReader::image_path, "camera"_a, "index"_a)
      .def("read_image", [](const RecordingReader& r, std::size_t cam, std::size_t index) {
            Image img;
            {
              nb::gil_scoped_release release;
              r.read_image(cam, index, img);
            }
            return image_to_numpy(std::move(img));
          }, "camera"_a, "index"_a, "Decodes one frame: a 2-D uint8 (gray8) or uint16 (gray16) array.")
      .def("has_groundtruth", &RecordingReader::has_groundtruth, "file"_a, "Whether groundtruth/FILE is listed, e.g. 'z.csv'.")
      .def("read_transforms", &RecordingReader::read_transforms, "name"_a,
           "groundtruth/NAME.yaml: {key: 16 numbers, 4x4 row-major}.")
      .def("read_groundtruth", [](const RecordingReader& r, const std::string& name) {
            GroundTruthTable t = r.read_groundtruth(name);
            const size_t rows = t.timestamps.size(), cols = t.columns.size();
            return nb::make_tuple(t.columns, to_numpy(std::move(t.timestamps)), to_numpy(std::move(t.values), {rows, cols}));
          }, "name"_a, "(columns, timestamps int64[N], values float64[N, C]) of groundtruth/NAME.csv.");

  nb::class_<RecordingWriter>(m, "RecordingWriter", "Writes a recording; refuses a folder that already holds one.")
      .def(nb::init<const std::filesystem::path&, RecordingInfo>(), "root"_a, "info"_a)
      .def("add_camera", &RecordingWriter::add_camera, "camera"_a, "Declares a camera (named camN); returns its index.")
      .def("write_frame", [](RecordingWriter& w, std::size_t cam, Timestamp t, const GrayArray& image) {
            const ImageView view = view_of(image);
            nb::gil_scoped_release release;  // PNG encoding; `image` is kept alive by the caller
            w.write_frame(cam, t, view);
          }, "camera"_a, "timestamp"_a, "image"_a)
      .def("write_groundtruth", [](RecordingWriter& w, const std::string& name, const std::vector<std::string>& columns,
                                   nb::ndarray<const std::int64_t, nb::ndim<1>, nb::c_contig> ts,
                                   nb::ndarray<const double, nb::ndim<2>, nb::c_contig> values) {
            if (values.shape(0) != ts.shape(0) || values.shape(1) != columns.size()) {
              throw Error("write_groundtruth: values must be [len(timestamps), len(columns)]");
            }
            GroundTruthTable t;
            t.columns = columns;
            t.timestamps.assign(ts.data(), ts.data() + ts.shape(0));
            t.values.assign(values.data(), values.data() + values.size());
            w.write_groundtruth(name, t);
          }, "name"_a, "columns"_a, "timestamps"_a, "values"_a)
      .def("write_transforms", &RecordingWriter::write_transforms, "name"_a, "transforms"_a,
           "Writes groundtruth/NAME.yaml: {key: 16 numbers, 4x4 row-major, metres}.")
      .def("close", &RecordingWriter::close, "Flushes everything and writes hmdtrack.yaml; further writes raise.")
      .def("abandon", &RecordingWriter::abandon,
           "Gives the recording up without writing hmdtrack.yaml, so that it is refused as incomplete.")
      .def("__enter__", [](RecordingWriter& w) -> RecordingWriter& { return w; }, nb::rv_policy::reference)
      // Leaving the block by an exception (an error, Ctrl-C) abandons the recording: no hmdtrack.yaml claims it whole.
      .def("__exit__", [](RecordingWriter& w, nb::handle exc_type, nb::handle, nb::handle) {
             if (exc_type.is_none()) w.close(); else w.abandon();
           }, "exc_type"_a.none(), "exc"_a.none(), "tb"_a.none());

  nb::class_<ModelPackage>(m, "ModelPackage", "A verified model package (docs/model-package.md).")
      .def_static("load", &ModelPackage::load, "root"_a, nb::call_guard<nb::gil_scoped_release>())
      .def_prop_ro("root", &ModelPackage::root)
      .def_prop_ro("name", [](const ModelPackage& p) { return p.manifest().name; })
      .def_prop_ro("trained", [](const ModelPackage& p) { return p.manifest().trained; })
      .def_prop_ro("description", [](const ModelPackage& p) { return p.manifest().description; })
      .def_prop_ro("y_dim", [](const ModelPackage& p) { return p.manifest().y_dim; })
      .def_prop_ro("z_dim", [](const ModelPackage& p) { return p.manifest().z_dim; })
      .def_prop_ro("has_int8", [](const ModelPackage& p) { return p.manifest().encoder_int8.has_value(); })
      .def_prop_ro("session_reference", [](const ModelPackage& p) { return session_reference(p.manifest()); },
                   "the cameras centred on a session reference taken during a neutral hold (empty: none)")
      .def_prop_ro("inputs", [](const ModelPackage& p) {
        nb::list l;
        for (const auto& in : p.manifest().inputs) l.append(input_dict(in));
        return l;
      })
      .def("encoder_path", &ModelPackage::encoder_path, "int8"_a = false);

  nb::class_<Preprocessor>(m, "Preprocessor", "Crop, resize and normalize one camera's images for one encoder input.")
      .def("__init__", [](Preprocessor* self, const ModelPackage& p, const std::string& role, int width, int height,
                          const std::string& pixel_format, std::optional<std::array<int, 4>> crop) {
            std::optional<CropBox> box;
            if (crop) box = CropBox{(*crop)[0], (*crop)[1], (*crop)[2], (*crop)[3]};
            new (self) Preprocessor(p.manifest().input(headset_role_arg(role)), width, height, format_arg(pixel_format), box);
          }, "package"_a, "role"_a, "width"_a, "height"_a, "pixel_format"_a = "gray8", "crop"_a = nb::none())
      .def("run", [](Preprocessor& p, const GrayArray& image) {
            std::vector<float> out(static_cast<size_t>(p.output_width()) * static_cast<size_t>(p.output_height()));
            p.run(view_of(image), out.data());
            return to_numpy(std::move(out), {static_cast<size_t>(p.output_height()), static_cast<size_t>(p.output_width())});
          }, "image"_a, "The encoder input tensor for this image, float32 [H, W].");

  nb::class_<Encoder>(m, "Encoder", "The headset encoder run by ONNX Runtime from the C++ core.")
      .def("__init__", [](Encoder* self, const ModelPackage& p, int threads, bool int8, const std::string& provider,
                          int session_horizon) {
            EncoderOptions options{threads, int8, provider};
            options.session_horizon = session_horizon;
            new (self) Encoder(p, options);
          }, "package"_a, "intra_op_threads"_a = 0, "int8"_a = false, "provider"_a = "cpu", "session_horizon"_a = 0)
      .def_prop_ro("session_normalized", &Encoder::session_normalized,
                   "whether run() standardizes each frame with the statistics of the session's frames so far")
      .def_prop_ro("session_frames", &Encoder::session_frames, "frames in the session's statistics")
      .def("reset_session", &Encoder::reset_session,
           "Forget the session's statistics: the next run() starts a new one. Not while another thread is in run().")
      .def_prop_ro("session_referenced", &Encoder::session_referenced,
                   "whether the package centres some cameras on a reference taken during a neutral hold")
      .def_prop_rw("neutral_hold", &Encoder::neutral_hold, &Encoder::set_neutral_hold,
                   "True while the wearer holds a neutral face: the frames run then are the session's reference "
                   "(a package without a session reference ignores it)")
      .def_prop_ro("reference_frames", &Encoder::reference_frames, "frames in the session's reference (0: none yet)")
      .def_prop_ro("provider", &Encoder::provider, "the execution provider in use (cpu after a fallback)")
      .def_prop_ro("fallback_reason", &Encoder::fallback_reason, "why the requested provider is not in use")
      .def("run", [](Encoder& e, Tensor mouth, Tensor eye_left, Tensor eye_right) {
            const Tensor* inputs[3] = {&mouth, &eye_left, &eye_right};
            for (CameraRole role : kHeadsetRoles) {
              const Tensor& t = *inputs[static_cast<size_t>(role)];
              if (t.size() != e.input_size(role)) {
                throw Error("Encoder.run: input '" + std::string(to_string(role)) + "' has " + std::to_string(t.size()) +
                            " values, the model takes " + std::to_string(e.input_size(role)));
              }
              std::memcpy(e.input(role), t.data(), t.size() * sizeof(float));
            }
            {
              nb::gil_scoped_release release;
              e.run();
            }
            const size_t n = static_cast<size_t>(e.y_dim());
            return nb::make_tuple(to_numpy(std::vector<float>(e.mu(), e.mu() + n)),
                                  to_numpy(std::vector<float>(e.log_sigma(), e.log_sigma() + n)));
          }, "mouth"_a, "eye_left"_a, "eye_right"_a, "(mu_y, log_sigma_y) for one headset frame of input tensors.")
      .def("time_runs", [](Encoder& e, int runs) {
            if (runs < 1) throw Error("Encoder.time_runs: runs must be at least 1");
            std::vector<double> ms(static_cast<size_t>(runs));
            {
              nb::gil_scoped_release release;
              for (double& t : ms) {
                const Timestamp t0 = monotonic_now();
                e.run();
                t = static_cast<double>(monotonic_now() - t0) / 1e6;
              }
            }
            return to_numpy(std::move(ms));
          }, "runs"_a,
          "Bare ONNX Runtime: `runs` back-to-back runs on the inputs of the last run() (bound tensors, "
          "timed in C++, no Python between them); milliseconds per run.");

  nb::class_<HeadsetFrameReader>(m, "HeadsetFrames",
                                 "Deterministic replay of a recording as synced, preprocessed headset frames: exactly "
                                 "the tensors the tracker feeds its encoder (for training, evaluation, debugging).")
      .def("__init__", [](HeadsetFrameReader* self, const std::filesystem::path& recording, const nb::list& inputs,
                          const std::map<std::string, std::array<int, 4>>& crops,
                          std::optional<std::filesystem::path> calibration) {
            std::vector<ModelInput> specs(kHeadsetRoles.size());
            std::vector<bool> seen(kHeadsetRoles.size(), false);
            for (nb::handle item : inputs) {
              nb::dict d = nb::cast<nb::dict>(item);
              ModelInput in;
              in.role = headset_role_arg(nb::cast<std::string>(d["role"]));
              in.name = d.contains("name") ? nb::cast<std::string>(d["name"]) : std::string(to_string(in.role));
              in.width = nb::cast<int>(d["width"]);
              in.height = nb::cast<int>(d["height"]);
              in.normalization = {nb::cast<double>(d["mean"]), nb::cast<double>(d["std"])};
              const auto r = static_cast<std::size_t>(in.role);
              if (seen[r]) throw Error("HeadsetFrames: role '" + std::string(to_string(in.role)) + "' given twice");
              seen[r] = true;
              specs[r] = in;
            }
            for (bool s : seen) {
              if (!s) throw Error("HeadsetFrames: `inputs` needs one entry per role: mouth, eye_left, eye_right");
            }
            const auto c = crops_or_calibration(crops, calibration);
            nb::gil_scoped_release release;
            new (self) HeadsetFrameReader(recording, specs, c);
          }, "recording"_a, "inputs"_a, "crops"_a = std::map<std::string, std::array<int, 4>>{},
          "calibration"_a = nb::none(),
          "inputs: one dict per role with role, width, height, mean, std (ModelPackage.inputs has this form).")
      .def("__iter__", [](nb::handle self) { return self; })
      .def("__next__", [](HeadsetFrameReader& reader) {
            std::array<std::vector<float>, 3> tensors;
            for (const ModelInput& in : reader.inputs()) {
              tensors[static_cast<size_t>(in.role)].resize(static_cast<size_t>(in.width) * static_cast<size_t>(in.height));
            }
            SyncedSet set;
            bool more;
            {
              nb::gil_scoped_release release;
              more = reader.next(set, {tensors[0].data(), tensors[1].data(), tensors[2].data()});
            }
            if (!more) throw nb::stop_iteration();
            nb::dict inputs;
            for (const ModelInput& in : reader.inputs()) {
              const auto r = static_cast<size_t>(in.role);
              inputs[std::string(to_string(in.role)).c_str()] =
                  to_numpy(std::move(tensors[r]), {static_cast<size_t>(in.height), static_cast<size_t>(in.width)});
            }
            nb::dict frame;
            frame["timestamp"] = set.timestamp;
            frame["frame_timestamps"] = std::array<Timestamp, 3>{set.items[0].timestamp, set.items[1].timestamp, set.items[2].timestamp};
            frame["frame_index"] = std::array<std::uint64_t, 3>{set.items[0].id, set.items[1].id, set.items[2].id};
            frame["skew_ns"] = set.skew_ns;
            frame["inputs"] = inputs;
            return frame;
          }, "{'timestamp', 'frame_timestamps', 'frame_index', 'skew_ns', 'inputs': {role: float32 [H, W]}}")
      .def_prop_ro("sync_stats", [](const HeadsetFrameReader& r) { return sync_stats_dict(r.sync_stats()); })
      .def_prop_ro("frames_in", &HeadsetFrameReader::frames_in);

  nb::class_<TrackResult>(m, "TrackResult", "The avatar code z for one headset frame H_t.")
      .def_ro("timestamp", &TrackResult::timestamp, "ns, of the headset frame's mouth image")
      .def_ro("frame_timestamps", &TrackResult::frame_timestamps, "ns, per role (mouth, eye_left, eye_right)")
      .def_ro("skew_ns", &TrackResult::skew_ns, "per role, relative to timestamp")
      .def_ro("frame_index", &TrackResult::frame_index, "row of each camera's data.csv")
      .def_ro("neutral_hold", &TrackResult::neutral_hold,
              "of the recording's neutral hold (stamped before its metadata neutral_hold_end_ns)")
      // Properties return fresh arrays (nb::cast: they own their copy, not a view into the result).
      .def_prop_ro("z", [](const TrackResult& r) { return nb::cast(to_numpy(std::vector<float>(r.z))); })
      .def_prop_ro("y", [](const TrackResult& r) { return nb::cast(to_numpy(std::vector<float>(r.y))); }, "mu_y")
      .def_prop_ro("log_sigma", [](const TrackResult& r) { return nb::cast(to_numpy(std::vector<float>(r.log_sigma))); });

  nb::class_<Tracker>(m, "Tracker", "Deterministic replay of a recording through sync, preprocessing, encoder and regressor.")
      .def("__init__", [](Tracker* self, const std::filesystem::path& recording, const std::filesystem::path& model,
                          int threads, bool int8, const std::map<std::string, std::array<int, 4>>& crops,
                          std::optional<std::filesystem::path> calibration, int session_horizon) {
            TrackerOptions options;
            options.encoder = {threads, int8};
            options.encoder.session_horizon = session_horizon;
            options.crops = crops_or_calibration(crops, calibration);
            nb::gil_scoped_release release;
            new (self) Tracker(recording, model, options);
          }, "recording"_a, "model"_a, "intra_op_threads"_a = 0, "int8"_a = false,
          "crops"_a = std::map<std::string, std::array<int, 4>>{}, "calibration"_a = nb::none(), "session_horizon"_a = 0)
      .def("__iter__", [](nb::handle self) { return self; })
      .def("__next__", [](Tracker& t) {
            auto result = std::make_unique<TrackResult>();
            bool more;
            {
              nb::gil_scoped_release release;
              more = t.next(*result);
            }
            if (!more) throw nb::stop_iteration();
            return result.release();
          }, nb::rv_policy::take_ownership)
      .def_prop_ro("stats", [](const Tracker& t) {
        const TrackerStats& s = t.stats();
        nb::dict d;
        d["frames_in"] = s.frames_in;
        d["results"] = s.results;
        d["sync"] = sync_stats_dict(s.sync);
        d["encode_seconds"] = s.encode_seconds;
        d["total_seconds"] = s.total_seconds;
        return d;
      })
      .def_prop_ro("model_name", [](const Tracker& t) { return t.manifest().name; })
      .def_prop_ro("model_trained", [](const Tracker& t) { return t.manifest().trained; });

  m.def("v4l2_devices", [](const std::vector<std::string>& paths) {
        nb::list out;
        for (const auto& d : list_v4l2_devices(paths)) {
          nb::dict item;
          item["path"] = d.path;
          item["card"] = d.card;
          item["driver"] = d.driver;
          item["bus"] = d.bus;
          nb::list formats;
          for (const auto& f : d.formats) {
            nb::dict fd;
            fd["fourcc"] = f.fourcc;
            fd["description"] = f.description;
            fd["sizes"] = f.sizes;
            formats.append(fd);
          }
          item["formats"] = formats;
          out.append(item);
        }
        return out;
      }, "paths"_a, "The streaming V4L2 capture devices among `paths`, with their formats and frame sizes.");

  nb::class_<HeadsetCalibration>(m, "HeadsetCalibration", "A headset calibration file as the SDK reads it (docs/calibration.md).")
      .def_static("load", &HeadsetCalibration::load, "path"_a)
      .def_ro("headset_id", &HeadsetCalibration::headset_id)
      .def_ro("method", &HeadsetCalibration::method)
      .def_prop_ro("crops", [](const HeadsetCalibration& c) {
        nb::dict d;
        static const char* flips[] = {"none", "horizontal", "vertical", "both"};
        for (const auto& [role, box] : c.crops()) {
          d[std::string(to_string(role)).c_str()] = nb::make_tuple(box.x, box.y, box.width, box.height, box.rotation_deg,
                                                                   flips[static_cast<int>(box.flip)]);
        }
        return d;
      }, "role -> (x, y, width, height, rotation_deg, flip)")
      .def_prop_ro("T_head_cam", [](const HeadsetCalibration& c) {
        nb::dict d;
        for (const auto& [role, cam] : c.cameras) {
          d[std::string(to_string(role)).c_str()] = std::vector<double>(cam.T_head_cam.begin(), cam.T_head_cam.end());
        }
        return d;
      }, "role -> 16 numbers, 4x4 row-major");

  // ---- the real-time tracker ---------------------------------------------------------------------
  nb::class_<LiveResult>(m, "LiveResult", "One z of the real-time tracker (OpenXR-like: sample time, validity, confidence).")
      .def_ro("sequence", &LiveResult::sequence)
      .def_ro("timestamp", &LiveResult::timestamp, "ns: capture time of the headset frame (its mouth frame)")
      .def_ro("host_capture_ns", &LiveResult::host_capture_ns)
      .def_ro("host_done_ns", &LiveResult::host_done_ns)
      .def_ro("latency_ns", &LiveResult::latency_ns, "capture → z, host clock")
      .def_ro("frame_timestamps", &LiveResult::frame_timestamps)
      .def_ro("frame_sequence", &LiveResult::frame_sequence)
      .def_ro("skew_ns", &LiveResult::skew_ns)
      .def_ro("sync_ns", &LiveResult::sync_ns)
      .def_ro("preprocess_ns", &LiveResult::preprocess_ns)
      .def_ro("encode_ns", &LiveResult::encode_ns)
      .def_ro("regress_ns", &LiveResult::regress_ns)
      .def_ro("confidence", &LiveResult::confidence, "exp(−mean σ²) over y's dimensions")
      .def_ro("is_valid", &LiveResult::is_valid)
      .def_ro("neutral_hold", &LiveResult::neutral_hold,
              "encoded as a frame of the wearer's neutral hold (the session reference of a package that has one)")
      // Views into the result (no copy); the array keeps the result alive.
      .def_prop_ro("z", [](nb::handle self) {
            const auto& r = nb::cast<const LiveResult&>(self);
            return nb::ndarray<nb::numpy, const float, nb::ndim<1>>(r.z.data(), {static_cast<size_t>(r.z_dim)}, self);
          }, nb::rv_policy::reference_internal)
      .def_prop_ro("y", [](nb::handle self) {
            const auto& r = nb::cast<const LiveResult&>(self);
            return nb::ndarray<nb::numpy, const float, nb::ndim<1>>(r.y.data(), {static_cast<size_t>(r.y_dim)}, self);
          }, nb::rv_policy::reference_internal, "mu_y")
      .def_prop_ro("log_sigma", [](nb::handle self) {
            const auto& r = nb::cast<const LiveResult&>(self);
            return nb::ndarray<nb::numpy, const float, nb::ndim<1>>(r.log_sigma.data(), {static_cast<size_t>(r.y_dim)}, self);
          }, nb::rv_policy::reference_internal);

  nb::class_<LiveTracker>(m, "LiveTracker",
                          "The real-time tracker: a source's frames through bounded queues, sync, preprocessing, "
                          "ONNX Runtime and A, on its own threads (docs/tracker.md).")
      .def_static("replay", [](const std::filesystem::path& recording, const std::filesystem::path& model, bool realtime,
                               double speed, bool loop, int threads, bool int8,
                               const std::map<std::string, std::array<int, 4>>& crops,
                               std::optional<std::pair<std::string, int>> osc, std::optional<std::filesystem::path> csv,
                               std::optional<std::filesystem::path> calibration, bool preload, const std::string& provider,
                               std::optional<int> inference_cpu, int session_horizon) {
            ReplayOptions replay;
            replay.preload = preload;
            replay.realtime = realtime;
            replay.speed = speed;
            replay.loop = loop;
            LiveTrackerOptions options;
            // Live, ONNX Runtime's threads sleep between frames and leave the cores to capture.
            options.encoder = {threads, int8, provider, /*spin=*/!realtime};
            options.encoder.session_horizon = session_horizon;
            options.crops = crops_or_calibration(crops, calibration);
            // Deterministic replay never drops: the queue holds the source back instead.
            options.capture_policy = realtime ? DropPolicy::drop_oldest : DropPolicy::block;
            if (!realtime) options.sync_queue = 16;
            options.inference_cpu = inference_cpu.value_or(kAutoCpu);
            return make_live(std::make_unique<ReplaySource>(recording, replay), model, options, osc, csv);
          }, "recording"_a, "model"_a, "realtime"_a = false, "speed"_a = 1.0, "loop"_a = false,
          "intra_op_threads"_a = 0, "int8"_a = false, "crops"_a = std::map<std::string, std::array<int, 4>>{},
          "osc"_a = nb::none(), "csv"_a = nb::none(), "calibration"_a = nb::none(), "preload"_a = false, "provider"_a = "cpu",
          "inference_cpu"_a = nb::none(), "session_horizon"_a = 0, nb::rv_policy::take_ownership,
          "A tracker replaying a recording: realtime (paced, may drop like a live camera) or deterministic.")
      .def_static("v4l2", [](const std::vector<std::map<std::string, std::string>>& cameras, const std::filesystem::path& model,
                             int threads, bool int8, std::optional<std::pair<std::string, int>> osc,
                             std::optional<std::filesystem::path> csv, std::optional<std::filesystem::path> calibration,
                             const std::string& provider, std::optional<int> inference_cpu, int session_horizon) {
            const std::vector<V4l2Camera> cams = v4l2_cameras_arg(cameras);
            LiveTrackerOptions options;
            options.encoder = {threads, int8, provider, /*spin=*/false};
            options.encoder.session_horizon = session_horizon;
            options.crops = crops_or_calibration({}, calibration);
            options.inference_cpu = inference_cpu.value_or(kAutoCpu);
            return make_live(std::make_unique<V4l2Source>(cams), model, options, osc, csv);
          }, "cameras"_a, "model"_a, "intra_op_threads"_a = 0, "int8"_a = false, "osc"_a = nb::none(),
          "csv"_a = nb::none(), "calibration"_a = nb::none(), "provider"_a = "cpu", "inference_cpu"_a = nb::none(),
          "session_horizon"_a = 0, nb::rv_policy::take_ownership,
          "A live tracker on V4L2 cameras: cameras = [{'device': '/dev/video0', 'role': 'mouth', 'width': '400', "
          "'height': '400', 'format': 'gray8', 'rate_hz': '90', 'exposure': '40'}, ...].")
      .def_static("push_source", [](const std::vector<std::map<std::string, std::string>>& cameras,
                                    const std::filesystem::path& model, int threads, bool int8, bool realtime,
                                    std::optional<std::pair<std::string, int>> osc, std::optional<std::filesystem::path> csv,
                                    std::optional<std::filesystem::path> calibration, const std::string& provider,
                                    std::optional<int> inference_cpu, int session_horizon) {
            std::vector<SourceCamera> cams;
            for (const auto& c : cameras) cams.push_back(camera_arg(c, "push"));
            LiveTrackerOptions options;
            options.encoder = {threads, int8, provider, /*spin=*/!realtime};
            options.encoder.session_horizon = session_horizon;
            options.capture_policy = realtime ? DropPolicy::drop_oldest : DropPolicy::block;
            options.crops = crops_or_calibration({}, calibration);
            options.inference_cpu = inference_cpu.value_or(kAutoCpu);
            return make_live(std::make_unique<PushSource>(cams), model, options, osc, csv);
          }, "cameras"_a, "model"_a, "intra_op_threads"_a = 0, "int8"_a = false, "realtime"_a = true,
          "osc"_a = nb::none(), "csv"_a = nb::none(), "calibration"_a = nb::none(), "provider"_a = "cpu",
          "inference_cpu"_a = nb::none(), "session_horizon"_a = 0, nb::rv_policy::take_ownership,
          "A tracker fed by push(): cameras = [{'role': 'mouth', 'width': '400', 'height': '400', 'format': 'gray8', "
          "'rate_hz': '90'}, ...]. realtime: a full queue drops its oldest frame; else push() waits.")
      .def("push", [](LiveTracker& t, const std::string& role_name, nb::handle array, Timestamp device_ns,
                      Timestamp host_ns, bool copy) {
            return push_array(pushed_source(t.source(), "LiveTracker.push"), role_name, array, device_ns, host_ns, copy,
                              "LiveTracker.push");
          }, "role"_a, "image"_a, "device_ns"_a, "host_ns"_a = 0, "copy"_a = false,
          "Delivers one camera frame (zero-copy unless copy=True: the array is kept alive until the pipeline is "
          "done with it, and must not be written meanwhile). False when it was not taken (not started, after "
          "end_of_stream(), or no room).")
      .def("end_of_stream", [](LiveTracker& t) {
            pushed_source(t.source(), "LiveTracker.end_of_stream").end_of_stream();
          },
          "No more frames will be pushed (the cameras closed): later pushes are not taken, and once every frame "
          "pushed has gone through `finished` is True and next() returns None after the last result "
          "(on_result's dispatcher's join() returns).")
      .def("start", &LiveTracker::start, nb::call_guard<nb::gil_scoped_release>())
      .def("stop", [](LiveTracker& t) { without_gil_then_drop_lent([&] { t.stop(); }); })
      .def_prop_ro("finished", &LiveTracker::finished)
      .def("reset_session", &LiveTracker::reset_session,
           "Start a new session of a session-normalized encoder with the next headset frame (a new wearer).")
      .def("set_neutral_hold", &LiveTracker::set_neutral_hold, "holding"_a,
           "Mark the headset frames encoded from now on as the wearer's neutral hold (True: during a calibration "
           "prompt, face relaxed, looking straight ahead) or not (False): the session reference of a package that "
           "has one.")
      .def("hold_neutral_for", [](LiveTracker& t, double seconds) {
            if (!(seconds > 0) || !(seconds < 9e9)) {  // 9e9 s: within int64 nanoseconds
              throw Error("LiveTracker.hold_neutral_for: a neutral hold lasts a positive time, got " +
                          std::to_string(seconds) + " s");
            }
            t.hold_neutral_for(std::chrono::nanoseconds(static_cast<std::int64_t>(std::llround(seconds * 1e9))));
          }, "seconds"_a,
           "A neutral hold of `seconds` in capture time: the headset frame staged next and those stamped less than "
           "`seconds` after it are the hold's (LiveResult.neutral_hold says which). set_neutral_hold(False) ends it "
           "early; a call after a hold has ended starts a new one, a call during a hold moves its end.")
      .def_prop_ro("inference_cpu", [](const LiveTracker& t) -> std::optional<int> {
            const int cpu = t.inference_cpu();
            return cpu >= 0 ? std::optional<int>(cpu) : std::nullopt;
          }, "the CPU start() pinned the inference thread to, or None (inference_cpu=None: the last CPU "
             "when ONNX Runtime runs on one thread and another is left; -1: none; N: CPU N)")
      .def("next", [](LiveTracker& t, double timeout_s) -> std::optional<LiveResult> {
            auto result = std::make_unique<LiveResult>();
            bool got = false;
            wait_in_slices(timeout_s, [&] {
              got = t.next(*result, std::chrono::milliseconds(50));
              return got || t.finished();
            });
            if (got) return *result;
            return std::nullopt;
          }, "timeout"_a = 1.0, "The next result in order, or None after `timeout` seconds or at the end.")
      .def("latest", [](const LiveTracker& t) -> std::optional<LiveResult> {
            LiveResult r;
            if (!t.latest(r)) return std::nullopt;
            return r;
          }, "The newest result so far (None before the first).")
      .def_prop_ro("stats", [](const LiveTracker& t) {
        const LiveStats s = t.stats();
        nb::dict d;
        d["frames_in"] = s.frames_in;
        d["results"] = s.results;
        d["capture_dropped"] = s.capture_dropped;
        d["results_dropped"] = s.results_dropped;
        d["encode_ns"] = s.encode_ns;
        d["sync"] = sync_stats_dict(s.sync);
        d["delivered"] = s.source.delivered;
        d["pool_exhausted"] = s.source.pool_exhausted;
        d["late"] = s.source.late;
        d["loops"] = s.source.loops;
        return d;
      })
      .def_prop_ro("model_name", [](const LiveTracker& t) { return t.manifest().name; })
      .def_prop_ro("model_trained", [](const LiveTracker& t) { return t.manifest().trained; })
      .def_prop_ro("session_reference", [](const LiveTracker& t) { return session_reference(t.manifest()); },
                   "the cameras its model centres on a session reference taken during a neutral hold (empty: none)")
      .def_prop_ro("source_neutral_hold_end", [](LiveTracker& t) { return t.source().neutral_hold_end(); },
                   "the instant (ns) before which its source's own session holds the face at rest (a replayed "
                   "recording's metadata neutral_hold_end_ns), or None");

  nb::class_<Recorder>(m, "Recorder",
                       "Writes a source's frames into a new recording (docs/recording-format.md): one writer thread a "
                       "camera, each frame under its capture timestamp; complete once stop() has returned.")
      .def_static("replay", [](const std::filesystem::path& recording, const std::filesystem::path& out, bool realtime,
                               double speed, std::size_t buffers, std::optional<double> neutral_hold,
                               std::optional<std::filesystem::path> calibration, std::optional<std::string> domain,
                               std::optional<std::string> headset_id, const std::map<std::string, std::string>& metadata) {
            ReplayOptions replay;
            replay.realtime = realtime;
            replay.speed = speed;
            RecorderOptions options = recorder_options(buffers, /*lossless=*/!realtime, neutral_hold, calibration);
            auto source = std::make_unique<ReplaySource>(recording, replay);
            const RecordingReader& original = source->recording();
            if (!calibration) options.calibration = calibration_of(original);  // the original's cameras, as they were
            RecordingInfo info = recording_info(domain.value_or(original.info().domain),
                                                headset_id.value_or(original.info().headset_id), metadata);
            return make_recorder(std::move(source), out, std::move(info), std::move(options));
          }, "recording"_a, "out"_a, "realtime"_a = false, "speed"_a = 1.0, "buffers"_a = 256,
          "neutral_hold"_a = nb::none(), "calibration"_a = nb::none(), "domain"_a = nb::none(), "headset_id"_a = nb::none(),
          "metadata"_a = std::map<std::string, std::string>{}, nb::rv_policy::take_ownership,
          "A recording's headset cameras recorded again: deterministic (every frame, the same as the original) or "
          "realtime (paced like live cameras; a frame finding no free buffer is lost and counted). Its neutral hold "
          "is kept unless neutral_hold (seconds from the first frame) is given; its cameras' intrinsics, distortion "
          "and T_BS unless a calibration is; its domain and headset id unless given. Ground truth is not copied.")
      .def_static("v4l2", [](const std::vector<std::map<std::string, std::string>>& cameras,
                             const std::filesystem::path& out, std::size_t buffers, std::optional<double> neutral_hold,
                             std::optional<std::filesystem::path> calibration, const std::string& domain,
                             const std::string& headset_id, const std::map<std::string, std::string>& metadata) {
            return make_recorder(std::make_unique<V4l2Source>(v4l2_cameras_arg(cameras)), out,
                                 recording_info(domain, headset_id, metadata),
                                 recorder_options(buffers, /*lossless=*/false, neutral_hold, calibration));
          }, "cameras"_a, "out"_a, "buffers"_a = 256, "neutral_hold"_a = nb::none(), "calibration"_a = nb::none(),
          "domain"_a = "real", "headset_id"_a = "", "metadata"_a = std::map<std::string, std::string>{},
          nb::rv_policy::take_ownership,
          "V4L2 cameras recorded (cameras as for LiveTracker.v4l2): their kernel timestamps, the Y plane of YUYV.")
      .def_static("push_source", [](const std::vector<std::map<std::string, std::string>>& cameras,
                                    const std::filesystem::path& out, bool lossless, std::size_t buffers,
                                    std::optional<double> neutral_hold, std::optional<std::filesystem::path> calibration,
                                    const std::string& domain, const std::string& headset_id,
                                    const std::map<std::string, std::string>& metadata) {
            std::vector<SourceCamera> cams;
            for (const auto& c : cameras) cams.push_back(camera_arg(c, "push"));
            return make_recorder(std::make_unique<PushSource>(cams), out, recording_info(domain, headset_id, metadata),
                                 recorder_options(buffers, lossless, neutral_hold, calibration));
          }, "cameras"_a, "out"_a, "lossless"_a = true, "buffers"_a = 256, "neutral_hold"_a = nb::none(),
          "calibration"_a = nb::none(), "domain"_a = "real", "headset_id"_a = "",
          "metadata"_a = std::map<std::string, std::string>{}, nb::rv_policy::take_ownership,
          "Frames pushed with push() recorded (cameras as for LiveTracker.push_source). lossless: push() waits for "
          "the writers rather than lose a frame.")
      .def("push", [](Recorder& r, const std::string& role_name, nb::handle array, Timestamp device_ns,
                      Timestamp host_ns, bool copy) {
            return push_array(pushed_source(r.source(), "Recorder.push"), role_name, array, device_ns, host_ns, copy,
                              "Recorder.push");
          }, "role"_a, "image"_a, "device_ns"_a, "host_ns"_a = 0, "copy"_a = false,
          "One camera frame, as LiveTracker.push; False when it was not taken (not started, after end_of_stream()).")
      .def("end_of_stream", [](Recorder& r) { pushed_source(r.source(), "Recorder.end_of_stream").end_of_stream(); },
           "No more frames will be pushed: finished becomes True once every frame is written.")
      .def("start", &Recorder::start, nb::call_guard<nb::gil_scoped_release>())
      .def("stop", [](Recorder& r) { without_gil_then_drop_lent([&] { r.stop(); }); },
           "Stops the source, writes what was taken and closes the recording (hmdtrack.yaml last); raises what made "
             "it fail, the recording then left without hmdtrack.yaml.")
      .def("wait", [](const Recorder& r, double timeout_s) {
            return wait_in_slices(timeout_s, [&] { return r.wait(std::chrono::milliseconds(50)); });
          }, "timeout"_a = 1.0, "True once the source has finished and every frame is written (False after timeout); "
             "raises what made the recording fail.")
      .def("abandon", [](Recorder& r) { without_gil_then_drop_lent([&] { r.abandon(); }); },
           "Stops and keeps nothing: no hmdtrack.yaml, so the reader refuses the folder as incomplete.")
      .def_prop_ro("finished", &Recorder::finished,
                   "True once the source has finished and every frame is written; raises what made the recording fail")
      .def_prop_ro("failed", &Recorder::failed, "whether the recording has failed (finished, wait and stop raise why)")
      .def_prop_ro("path", &Recorder::path)
      .def_prop_ro("stats", [](const Recorder& r) {
        const RecorderStats s = r.stats();
        nb::dict d;
        d["frames_in"] = s.frames_in;
        d["written"] = s.written;
        d["dropped"] = s.dropped;
        d["out_of_order"] = s.out_of_order;
        d["written_by_camera"] = s.written_by_camera;
        return d;
      });
}
