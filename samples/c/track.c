/* SPDX-License-Identifier: Apache-2.0 */
/* Tracking a headset through the stable C ABI (libhmdtrack_c.so.1, hmdtrack/hmdtrack.h): the three IR cameras
 * in, the avatar code z out, at camera rate. C99; no C++ compiler or CMake needed on the integrator's side:
 *
 *   cc -std=c99 track.c -I PREFIX/include -L PREFIX/lib -lhmdtrack_c -Wl,-rpath,PREFIX/lib -o track
 *
 *   track MODEL --recording DIR [--realtime]           a recording, replayed (deterministic, or as if live)
 *   track MODEL --v4l2 mouth=/dev/video0 eye_left=/dev/video2 eye_right=/dev/video4 [--size 400x400] [--fps 90]
 *
 * The same lines as samples/cpp/track: per headset frame its capture timestamp (ns), whether it was the neutral
 * hold's, and z. Live cameras get the one-second neutral hold a model with a session reference expects. */
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <hmdtrack/hmdtrack.h>

static volatile sig_atomic_t stop_requested = 0;

static void on_signal(int signal_number) {
  (void)signal_number;
  stop_requested = 1;
}

static int usage(void) {
  fprintf(stderr,
          "usage: track MODEL --recording DIR [--realtime]\n"
          "       track MODEL --v4l2 ROLE=DEVICE... [--size WxH] [--fps HZ]\n");
  return 2;
}

/* "mouth=/dev/video0" → role and device; 0 when it is not ROLE=DEVICE. */
static int parse_device(const char* arg, hmdtrack_v4l2_camera* camera) {
  static const char* const roles[3] = {"mouth", "eye_left", "eye_right"};
  const char* eq = strchr(arg, '=');
  int k;
  if (eq == NULL) return 0;
  for (k = 0; k < 3; ++k) {
    if ((size_t)(eq - arg) == strlen(roles[k]) && strncmp(arg, roles[k], strlen(roles[k])) == 0) {
      camera->role = k; /* an hmdtrack_role */
      camera->device = eq + 1;
      return 1;
    }
  }
  return 0;
}

static int fail(const char* what) {
  fprintf(stderr, "track: %s\n", what);
  return 1;
}

int main(int argc, char** argv) {
  const char* model;
  const char* recording = NULL;
  hmdtrack_v4l2_camera cameras[3];
  size_t devices = 0;
  int realtime = 0, width = 400, height = 400, i;
  double fps = 90.0;
  hmdtrack_options options;
  hmdtrack_live* live = NULL;
  hmdtrack_live_stats stats;
  hmdtrack_result result;
  float* z;
  int holding = 0;

  if (argc < 4) return usage();
  model = argv[1];
  for (i = 2; i < argc; ++i) {
    if (strcmp(argv[i], "--recording") == 0 && i + 1 < argc) {
      recording = argv[++i];
    } else if (strcmp(argv[i], "--realtime") == 0) {
      realtime = 1;
    } else if (strcmp(argv[i], "--v4l2") == 0) {
      while (i + 1 < argc && strncmp(argv[i + 1], "--", 2) != 0) {
        if (devices == 3 || !parse_device(argv[++i], &cameras[devices])) return usage();
        ++devices;
      }
    } else if (strcmp(argv[i], "--size") == 0 && i + 1 < argc) {
      if (sscanf(argv[++i], "%dx%d", &width, &height) != 2) return usage();
    } else if (strcmp(argv[i], "--fps") == 0 && i + 1 < argc) {
      fps = atof(argv[++i]);
    } else {
      return usage();
    }
  }
  if ((recording == NULL) == (devices == 0)) return usage();
  if (hmdtrack_abi_version() != HMDTRACK_ABI_VERSION) return fail("libhmdtrack_c is not the ABI this was built for");

  hmdtrack_options_init(&options, sizeof options);
  if (recording != NULL) {
    /* Deterministic (not --realtime): every frame, at the tracker's pace, whatever options.lossless says. In real
     * time the default (lossless 0) drops the oldest frames when the tracker falls behind, as live cameras would. */
    if (hmdtrack_live_create_replay(recording, realtime, 1.0, model, &options, &live) != HMDTRACK_OK) {
      return fail(hmdtrack_last_error()); /* names the file, field or device */
    }
  } else {
    size_t k;
    for (k = 0; k < devices; ++k) {
      cameras[k].width = width;
      cameras[k].height = height;
      cameras[k].format = HMDTRACK_FORMAT_GRAY8;
      cameras[k].rate_hz = fps;
      cameras[k].exposure = -1; /* the device's own */
    }
    if (hmdtrack_live_create_v4l2(cameras, devices, model, &options, &live) != HMDTRACK_OK) {
      return fail(hmdtrack_last_error());
    }
    if (hmdtrack_live_has_session_reference(live)) {
      fprintf(stderr, "hold a neutral face for a second: relax it and look straight ahead\n");
      hmdtrack_live_hold_neutral_for(live, 1000000000); /* in the cameras' time, from the first headset frame */
    }
  }

  z = malloc(sizeof(float) * hmdtrack_live_z_dim(live));
  memset(&result, 0, sizeof result);
  result.struct_size = sizeof result;
  result.z = z;
  result.z_capacity = hmdtrack_live_z_dim(live);
  signal(SIGINT, on_signal);
  if (z == NULL || hmdtrack_live_start(live) != HMDTRACK_OK) {
    fprintf(stderr, "track: %s\n", z == NULL ? "out of memory" : hmdtrack_last_error());
    free(z);
    hmdtrack_live_destroy(live);
    return 1;
  }
  while (!stop_requested) {
    uint32_t k;
    const hmdtrack_status status = hmdtrack_live_next(live, &result, 100000000); /* 100 ms */
    if (status == HMDTRACK_TIMEOUT) continue;
    if (status == HMDTRACK_END) break;
    if (status != HMDTRACK_OK) {
      fprintf(stderr, "track: %s\n", hmdtrack_last_error()); /* the pipeline failed: it says why */
      free(z);
      hmdtrack_live_destroy(live);
      return 1;
    }
    if (holding && !result.neutral_hold) fprintf(stderr, "neutral hold done\n");
    holding = result.neutral_hold;
    printf("%lld %d", (long long)result.timestamp_ns, result.neutral_hold ? 1 : 0);
    for (k = 0; k < result.z_dim; ++k) printf(" %.9g", z[k]);
    printf("\n");
  }
  hmdtrack_live_stop(live);
  memset(&stats, 0, sizeof stats);
  stats.struct_size = sizeof stats;
  hmdtrack_live_stats_get(live, &stats);
  fprintf(stderr, "frames in: %llu  headset frames out: %llu  capture dropped: %llu\n",
          (unsigned long long)stats.frames_in, (unsigned long long)stats.results,
          (unsigned long long)stats.capture_dropped);
  free(z);
  hmdtrack_live_destroy(live);
  return 0;
}
