/* SPDX-License-Identifier: Apache-2.0 */
/**
 * @file
 * @brief The stable C ABI of the hmdtrack SDK: `libhmdtrack_c.so.1`.
 *
 * For runtimes that do not link C++ (a C engine, Rust, C#, a Unity or Godot plugin) and for integrators who
 * want a binary that later SDK releases can replace without a rebuild. Everything is behind opaque handles
 * and plain structs; no C++ type, exception or allocator crosses this boundary.
 *
 * Stability rules (docs/c-api.md):
 * - The library's soname carries HMDTRACK_ABI_VERSION: a release that breaks this ABI changes both. Every
 *   exported symbol is versioned HMDTRACK_1 and only `hmdtrack_*` symbols are exported.
 * - Structs the caller fills or receives start with `struct_size` (set it to `sizeof` the struct as your
 *   header has it): a later release may append fields, and reads or writes only the ones your size covers.
 *   The camera descriptions, passed as arrays, have no struct_size: they are fixed for ABI 1 (a release that
 *   needs more adds a create function).
 * - Enumerations may gain values; a caller treats an unknown status as an error. Roles and pixel formats travel
 *   as int32_t (an hmdtrack_role, an hmdtrack_pixel_format), so that any value a caller passes is defined and
 *   refused by name when it is not one of them.
 *
 * Errors: every call that can fail returns an hmdtrack_status. A negative status is an error, and
 * hmdtrack_last_error() gives its message (the file, field or argument, and what was expected) on the thread
 * that made the call. Non-negative statuses other than HMDTRACK_OK are outcomes, not errors (the end of a
 * recording, a timeout).
 *
 * Threads: a handle's functions may be called from any thread unless said otherwise; create, on_result, start,
 * stop and destroy one handle from one thread at a time, and destroy it only when no other call on it is running.
 *
 * The headset cameras are three for ABI 1 (hmdtrack_role); the per-role arrays of the structs are indexed by it.
 */
#ifndef HMDTRACK_H
#define HMDTRACK_H

#include <stddef.h>
#include <stdint.h>

#if defined(_WIN32)
#if defined(HMDTRACK_C_BUILDING)
#define HMDTRACK_C_API __declspec(dllexport)
#else
#define HMDTRACK_C_API __declspec(dllimport)
#endif
#else
#define HMDTRACK_C_API __attribute__((visibility("default")))
#endif

#ifdef __cplusplus
extern "C" {
#endif

/** The ABI this header describes; libhmdtrack_c.so.N implements ABI N. */
#define HMDTRACK_ABI_VERSION 1

typedef enum hmdtrack_status {
  HMDTRACK_OK = 0,
  /** next(): no result is left: the recording has been replayed, or the live stream ended and is drained. */
  HMDTRACK_END = 1,
  /** next(): no result came within the timeout. */
  HMDTRACK_TIMEOUT = 2,
  /** latest(): no result yet. */
  HMDTRACK_NONE_YET = 3,
  /** push(): the frame was not taken (not started, stopped, after end of stream, or every buffer in use:
   * counted in the stats). A live camera's frame is lost so; nothing else changes. */
  HMDTRACK_NOT_DELIVERED = 4,
  /** A NULL handle or pointer, a struct_size too small, an unknown role or format, a value out of range. */
  HMDTRACK_ERROR_INVALID_ARGUMENT = -1,
  /** The SDK refused or failed: a file or model that cannot be read, a device that cannot be opened, a
   * frame that does not match its camera, a pipeline that failed. */
  HMDTRACK_ERROR = -2,
  /** A result buffer is smaller than the model's code: hmdtrack_*_z_dim() says how large it must be. */
  HMDTRACK_ERROR_BUFFER_TOO_SMALL = -3,
  /** A call made in the wrong state (on_result after start, push on a tracker whose source is not pushed). */
  HMDTRACK_ERROR_STATE = -4,
  /** Anything else (out of memory, a bug): the message says what. */
  HMDTRACK_ERROR_INTERNAL = -5,
  HMDTRACK_STATUS_MAX_ENUM = 0x7FFFFFFF /* every enumeration here is 32 bits wide */
} hmdtrack_status;

/** The camera's part of the face, in the encoder's branch order (paper §5.1: H^m, H^l, H^r). */
typedef enum hmdtrack_role {
  HMDTRACK_ROLE_MOUTH = 0,
  HMDTRACK_ROLE_EYE_LEFT = 1,
  HMDTRACK_ROLE_EYE_RIGHT = 2,
  HMDTRACK_ROLE_MAX_ENUM = 0x7FFFFFFF
} hmdtrack_role;

/** Pixel layout. GRAY16 is little-endian, as V4L2's Y16; YUYV's Y bytes are the image. */
typedef enum hmdtrack_pixel_format {
  HMDTRACK_FORMAT_GRAY8 = 0,
  HMDTRACK_FORMAT_GRAY16 = 1,
  HMDTRACK_FORMAT_YUYV = 2,
  HMDTRACK_FORMAT_MAX_ENUM = 0x7FFFFFFF
} hmdtrack_pixel_format;

/** hmdtrack_options.inference_cpu: the last CPU the starting thread may use (the default). */
#define HMDTRACK_AUTO_CPU (-2)
/** hmdtrack_options.inference_cpu: nothing pinned. */
#define HMDTRACK_ANY_CPU (-1)

/** The ABI version of the loaded library (compare with HMDTRACK_ABI_VERSION). */
HMDTRACK_C_API uint32_t hmdtrack_abi_version(void);
/** The SDK's release, e.g. "0.1.0". Static storage. */
HMDTRACK_C_API const char* hmdtrack_version(void);
/** The message of this thread's last failed call ("" before any). Valid until this thread's next call into
 * the library. */
HMDTRACK_C_API const char* hmdtrack_last_error(void);
/** "HMDTRACK_OK", "HMDTRACK_END", ...; "unknown status" for others. Static storage. */
HMDTRACK_C_API const char* hmdtrack_status_name(hmdtrack_status status);

/** How a tracker runs its model. Fill it with hmdtrack_options_init(). */
typedef struct hmdtrack_options {
  size_t struct_size;
  /** Non-zero: the package's int8 encoder (an error if it has none). */
  int32_t int8;
  /** ONNX Runtime's intra-op threads; 0 for its default. */
  int32_t intra_op_threads;
  /** A headset calibration file (`hmdtrack calibrate extrinsics`) whose crop boxes to use; NULL: whole
   * images. Copied at creation. */
  const char* calibration;
  /** A result is valid when finite and at least this confident (0.05, LiveTracker's default). */
  float min_confidence;
  /** Live trackers: the inference thread's CPU: HMDTRACK_AUTO_CPU, HMDTRACK_ANY_CPU, or a CPU number. */
  int32_t inference_cpu;
  /** Live trackers fed by push(): non-zero makes a full capture queue block push() instead of dropping its
   * oldest frame (every pushed frame is encoded; for pushed recordings and tests, not for cameras). A recording
   * replayed deterministically always blocks. */
  int32_t lossless;
  /** Zero (hmdtrack_options_init sets it): keeps the struct's end on 8 bytes, so that a field appended later is
   * past the end of this one's sizeof. */
  int32_t reserved0;
} hmdtrack_options;

/** Sets struct_size and every field it covers to its default: `hmdtrack_options o; hmdtrack_options_init(&o,
 * sizeof o);` (the size is yours, so that a later library never writes past your struct). */
HMDTRACK_C_API void hmdtrack_options_init(hmdtrack_options* options, size_t struct_size);

/** One avatar code z for one headset frame (OpenXR's XrFaceExpressionWeights is the model: the caller owns
 * the buffers and says their capacity):
 * `hmdtrack_result r = {0}; r.struct_size = sizeof r; r.z = buffer; r.z_capacity = n;`. */
typedef struct hmdtrack_result {
  size_t struct_size;
  /* In: where to write. z is required; y (mu_y) and log_sigma (log sigma_y) may be NULL. A capacity below the
   * model's dimension fails with HMDTRACK_ERROR_BUFFER_TOO_SMALL and writes nothing. In a result passed to an
   * on_result callback these point at the library's own memory, valid during the call. */
  float* z;
  uint32_t z_capacity;
  float* y;
  uint32_t y_capacity;
  float* log_sigma;
  uint32_t log_sigma_capacity;
  /* Out. */
  uint32_t z_dim;
  uint32_t y_dim;
  /** Results produced so far, from 0 (a gap in what a poller sees is a dropped result). */
  uint64_t sequence;
  /** The headset frame's capture time: its mouth frame's device timestamp, ns. */
  int64_t timestamp_ns;
  /** Each camera's frame, by hmdtrack_role: its device timestamp and its skew from timestamp_ns. */
  int64_t frame_timestamp_ns[3];
  int64_t skew_ns[3];
  /** Live: host monotonic clock at the mouth frame's capture and when z was ready, and their difference;
   * replay: 0. */
  int64_t host_capture_ns;
  int64_t host_done_ns;
  int64_t latency_ns;
  /** exp(−mean σ²) over y (docs/tracker.md): 1 when the encoder is sure, e⁻¹ when as unsure as its prior. */
  float confidence;
  /** Non-zero: z and y finite and confidence at least the options' min_confidence. */
  int32_t is_valid;
  /** Non-zero: encoded as a frame of the wearer's neutral hold (the session reference). */
  int32_t neutral_hold;
  /** Written as zero: keeps the struct's end on 8 bytes (see hmdtrack_options.reserved0). */
  int32_t reserved0;
} hmdtrack_result;


/* ---- Replay: a recording, every frame, deterministic ------------------------------------------------------ */

/** Deterministic replay of a recording (docs/recording-format.md) through a model package: every headset
 * frame encoded in order, at the caller's pace; the same inputs give the same z. */
typedef struct hmdtrack_replay hmdtrack_replay;

/** Opens `recording` with the model package at `model`. options may be NULL (the defaults). */
HMDTRACK_C_API hmdtrack_status hmdtrack_replay_open(const char* recording, const char* model,
                                                    const hmdtrack_options* options, hmdtrack_replay** out);
/** The next result: HMDTRACK_OK, or HMDTRACK_END after the last. One thread at a time. */
HMDTRACK_C_API hmdtrack_status hmdtrack_replay_next(hmdtrack_replay* replay, hmdtrack_result* result);
HMDTRACK_C_API uint32_t hmdtrack_replay_z_dim(const hmdtrack_replay* replay);
HMDTRACK_C_API uint32_t hmdtrack_replay_y_dim(const hmdtrack_replay* replay);
/** NULL is a no-op. */
HMDTRACK_C_API void hmdtrack_replay_close(hmdtrack_replay* replay);

/* ---- Live: cameras pushed by the caller, V4L2 cameras, or a recording in real time ------------------------- */

/** The threaded real-time tracker (docs/tracker.md): capture, sync, preprocessing, encoder and regressor on
 * threads of its own; results by polling (next, latest) or a callback. */
typedef struct hmdtrack_live hmdtrack_live;

/** A camera the caller will push frames of. */
typedef struct hmdtrack_camera {
  int32_t role; /**< an hmdtrack_role */
  int32_t width;
  int32_t height;
  int32_t format; /**< an hmdtrack_pixel_format */
  double rate_hz;
} hmdtrack_camera;

/** A V4L2 camera to open (Linux). exposure < 0 leaves the device's own. */
typedef struct hmdtrack_v4l2_camera {
  const char* device;
  int32_t role; /**< an hmdtrack_role */
  int32_t width;
  int32_t height;
  int32_t format; /**< an hmdtrack_pixel_format */
  double rate_hz;
  int32_t exposure;
} hmdtrack_v4l2_camera;

/** A tracker fed by hmdtrack_live_push(): the three headset cameras described in `cameras` (`count` 3). */
HMDTRACK_C_API hmdtrack_status hmdtrack_live_create_push(const hmdtrack_camera* cameras, size_t count,
                                                         const char* model, const hmdtrack_options* options,
                                                         hmdtrack_live** out);
/** A tracker over V4L2 cameras; fails naming the device that cannot be opened or refuses the format. */
HMDTRACK_C_API hmdtrack_status hmdtrack_live_create_v4l2(const hmdtrack_v4l2_camera* cameras, size_t count,
                                                         const char* model, const hmdtrack_options* options,
                                                         hmdtrack_live** out);
/** A tracker replaying a recording as live cameras: `realtime` non-zero delivers each frame at its recorded
 * time scaled by 1 / speed (a slow consumer loses frames, as with a camera), zero every frame at the
 * pipeline's pace (none dropped, whatever options.lossless says). The recording's neutral hold is marked as the
 * wearer's. */
HMDTRACK_C_API hmdtrack_status hmdtrack_live_create_replay(const char* recording, int32_t realtime, double speed,
                                                           const char* model, const hmdtrack_options* options,
                                                           hmdtrack_live** out);

/** Called with every result on the pipeline thread, in order (the result's buffers are the library's, valid
 * during the call). Keep it short: the next frame waits for it. Before start(). It must not stop or destroy its
 * handle (both would wait for the thread it runs on): stop is refused there with HMDTRACK_ERROR_STATE, destroy
 * frees nothing and sets hmdtrack_last_error(); call them from another thread. */
typedef void (*hmdtrack_result_callback)(const hmdtrack_result* result, void* user_data);
HMDTRACK_C_API hmdtrack_status hmdtrack_live_on_result(hmdtrack_live* live, hmdtrack_result_callback callback,
                                                       void* user_data);
/** Starts the handle, once: a second start, or one after stop, is refused (HMDTRACK_ERROR_STATE). */
HMDTRACK_C_API hmdtrack_status hmdtrack_live_start(hmdtrack_live* live);
/** Stops the source and joins the threads; results already made stay for next(). Not from the result callback. */
HMDTRACK_C_API hmdtrack_status hmdtrack_live_stop(hmdtrack_live* live);
/** Stops it if running, then frees it. NULL is a no-op. Not from the result callback (there it frees nothing). */
HMDTRACK_C_API void hmdtrack_live_destroy(hmdtrack_live* live);

/** Copies one frame in and delivers it: `size` bytes at `data`, rows of `stride` bytes (at least the camera's
 * height rows: (height − 1) × stride + a row's bytes); device_ns is the camera's timestamp, host_ns the host
 * monotonic clock at capture (0: now). HMDTRACK_NOT_DELIVERED when not taken. Any thread. */
HMDTRACK_C_API hmdtrack_status hmdtrack_live_push(hmdtrack_live* live, int32_t role, const void* data, size_t size,
                                                  int32_t stride, int64_t device_ns, int64_t host_ns);
/** Lends memory instead of copying it (zero-copy): `release(context)` runs once the pipeline lets go of the
 * frame, exactly once, also when the frame is refused or not delivered. It may run on any thread and before
 * the call that lent it returns: in this call (refused, not delivered, every buffer in use), in another
 * camera's push (a full queue dropping its oldest frame), in the pipeline's threads, or in stop and destroy —
 * so it must not take a lock held around a push. */
HMDTRACK_C_API hmdtrack_status hmdtrack_live_push_lent(hmdtrack_live* live, int32_t role, const void* data,
                                                       size_t size, int32_t stride, int64_t device_ns,
                                                       int64_t host_ns, void (*release)(void* context),
                                                       void* context);
/** No more frames will be pushed: once every pushed frame has gone through, next() returns HMDTRACK_END and
 * hmdtrack_live_finished() is non-zero. Later pushes are not delivered. */
HMDTRACK_C_API hmdtrack_status hmdtrack_live_end_of_stream(hmdtrack_live* live);

/** The next result in order, waiting up to timeout_ns (INT64_MAX: as long as it takes): HMDTRACK_OK,
 * HMDTRACK_TIMEOUT, or HMDTRACK_END once the source has finished and every result has been taken. */
HMDTRACK_C_API hmdtrack_status hmdtrack_live_next(hmdtrack_live* live, hmdtrack_result* result, int64_t timeout_ns);
/** The newest result so far (HMDTRACK_NONE_YET before the first); does not take it from next(). */
HMDTRACK_C_API hmdtrack_status hmdtrack_live_latest(hmdtrack_live* live, hmdtrack_result* result);
/** Non-zero once the source has finished and every frame has gone through (results may still wait for next()),
 * or once the pipeline has failed (next() then returns the error). */
HMDTRACK_C_API int32_t hmdtrack_live_finished(const hmdtrack_live* live);

/** Where every frame went. */
typedef struct hmdtrack_live_stats {
  size_t struct_size;
  uint64_t frames_in;        /**< frames the pipeline took from the capture queue */
  uint64_t results;
  uint64_t capture_dropped;  /**< dropped by the capture queue (the pipeline fell behind) */
  uint64_t results_dropped;  /**< results no poller took before the result queue overflowed */
  uint64_t delivered;        /**< frames the source delivered */
  uint64_t pool_exhausted;   /**< frames lost because every buffer was in use */
  uint64_t unmatched[3];     /**< per role: frames the synchronizer found no partners for */
  uint64_t encode_ns;        /**< total encoder time of the results */
  /* Appended to ABI 1's first form of the struct, which ended at encode_ns: written when struct_size holds
     them (a library older than them leaves them as the caller set them). */
  uint64_t out_of_order[3];  /**< per role: frames refused as not after that camera's previous one (another clock?) */
  uint64_t flushed[3];       /**< per role: frames still waiting for partners when the stream ended */
  uint64_t late;             /**< real-time replay: frames delivered more than 1 ms after their time */
} hmdtrack_live_stats;

HMDTRACK_C_API hmdtrack_status hmdtrack_live_stats_get(const hmdtrack_live* live, hmdtrack_live_stats* stats);
/** A new session (headset put on, another wearer): the next frame is standardized without earlier ones. */
HMDTRACK_C_API hmdtrack_status hmdtrack_live_reset_session(hmdtrack_live* live);
/** Marks the frames from now on as the wearer's neutral hold (non-zero) or not (zero). */
HMDTRACK_C_API hmdtrack_status hmdtrack_live_set_neutral_hold(hmdtrack_live* live, int32_t holding);
/** A neutral hold of duration_ns in the cameras' time, from the next frame (LiveTracker::hold_neutral_for). */
HMDTRACK_C_API hmdtrack_status hmdtrack_live_hold_neutral_for(hmdtrack_live* live, int64_t duration_ns);
/** Non-zero when the model centres cameras on the wearer's neutral hold (a session reference, docs/tracker.md):
 * a live session then starts with one (hold_neutral_for, or set_neutral_hold during a calibration prompt). */
HMDTRACK_C_API int32_t hmdtrack_live_has_session_reference(const hmdtrack_live* live);
HMDTRACK_C_API uint32_t hmdtrack_live_z_dim(const hmdtrack_live* live);
HMDTRACK_C_API uint32_t hmdtrack_live_y_dim(const hmdtrack_live* live);

#ifdef __cplusplus
}
#endif

#endif /* HMDTRACK_H */
