// SPDX-License-Identifier: Apache-2.0
#include "util/thread_name.hpp"

#if defined(__linux__)
#include <pthread.h>
#endif

namespace hmdtrack::detail {

void name_this_thread(const char* name) {
#if defined(__linux__)
  pthread_setname_np(pthread_self(), name);
#else
  (void)name;
#endif
}

}  // namespace hmdtrack::detail
