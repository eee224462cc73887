/* SPDX-License-Identifier: Apache-2.0 */
/* The C ABI from C: a program compiled as C99, linked against libhmdtrack_c.so alone, replays a recording and
 * checks what a C caller relies on (statuses, dimensions, the end, an error's message). Usage:
 * c_api_replay RECORDING MODEL; exits 0 when every check holds and prints each one that does not. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "hmdtrack/hmdtrack.h"

static int failures = 0;

#define CHECK(cond)                                                     \
  do {                                                                  \
    if (!(cond)) {                                                      \
      fprintf(stderr, "%s:%d: failed: %s (%s)\n", __FILE__, __LINE__, #cond, hmdtrack_last_error()); \
      ++failures;                                                       \
    }                                                                   \
  } while (0)

int main(int argc, char** argv) {
  if (argc != 3) {
    fprintf(stderr, "usage: %s RECORDING MODEL\n", argv[0]);
    return 2;
  }
  CHECK(hmdtrack_abi_version() == HMDTRACK_ABI_VERSION);

  hmdtrack_replay* replay = NULL;
  CHECK(hmdtrack_replay_open(argv[1], "/nonexistent/model", NULL, &replay) == HMDTRACK_ERROR);
  CHECK(strstr(hmdtrack_last_error(), "/nonexistent/model") != NULL);

  hmdtrack_options options;
  hmdtrack_options_init(&options, sizeof options);
  options.intra_op_threads = 1;
  if (hmdtrack_replay_open(argv[1], argv[2], &options, &replay) != HMDTRACK_OK) {
    fprintf(stderr, "%s\n", hmdtrack_last_error());
    return 1;
  }
  CHECK(hmdtrack_replay_z_dim(replay) == 256);
  float z[256];
  hmdtrack_result result = {0};
  result.struct_size = sizeof result;
  result.z = z;
  result.z_capacity = 256;
  unsigned n = 0, held = 0;
  double energy = 0;
  hmdtrack_status status;
  while ((status = hmdtrack_replay_next(replay, &result)) == HMDTRACK_OK) {
    CHECK(result.z_dim == 256 && result.sequence == n && result.is_valid);
    for (int i = 0; i < 256; ++i) energy += (double)z[i] * z[i];
    held += result.neutral_hold != 0;
    ++n;
  }
  CHECK(status == HMDTRACK_END);
  CHECK(n > 40);
  CHECK(held > 0 && held < n);
  CHECK(isfinite(energy) && energy > 0);
  hmdtrack_replay_close(replay);
  printf("%u results, %u of the neutral hold, mean z² %.4f\n", n, held, n ? energy / (256.0 * n) : 0.0);
  return failures == 0 ? 0 : 1;
}
