// SPDX-License-Identifier: Apache-2.0
#include "util/affinity.hpp"

#include <cstring>

#include "hmdtrack/error.hpp"

#if defined(__linux__)
#include <pthread.h>
#include <sched.h>
#endif

namespace hmdtrack::detail {

std::vector<int> allowed_cpus() {
  std::vector<int> cpus;
#if defined(__linux__)
  cpu_set_t set;
  CPU_ZERO(&set);
  if (pthread_getaffinity_np(pthread_self(), sizeof set, &set) != 0) return cpus;
  for (int cpu = 0; cpu < CPU_SETSIZE; ++cpu) {
    if (CPU_ISSET(cpu, &set)) cpus.push_back(cpu);
  }
#endif
  return cpus;
}

void run_this_thread_on(const std::vector<int>& cpus) {
#if defined(__linux__)
  cpu_set_t set;
  CPU_ZERO(&set);
  for (int cpu : cpus) {
    if (cpu < 0 || cpu >= CPU_SETSIZE) throw Error("CPU " + std::to_string(cpu) + " does not exist");
    CPU_SET(cpu, &set);
  }
  if (const int e = pthread_setaffinity_np(pthread_self(), sizeof set, &set); e != 0) {
    throw Error("cannot run a thread on CPUs " + cpu_list(cpus) + ": " + std::strerror(e));
  }
#else
  (void)cpus;
#endif
}

std::string cpu_list(const std::vector<int>& cpus) {
  std::string s;
  for (std::size_t i = 0; i < cpus.size();) {
    std::size_t j = i;
    while (j + 1 < cpus.size() && cpus[j + 1] == cpus[j] + 1) ++j;
    if (!s.empty()) s += ",";
    s += std::to_string(cpus[i]);
    if (j > i) s += "-" + std::to_string(cpus[j]);
    i = j + 1;
  }
  return s;
}

}  // namespace hmdtrack::detail
