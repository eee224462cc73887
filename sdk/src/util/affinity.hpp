// SPDX-License-Identifier: Apache-2.0
#pragma once

#include <string>
#include <vector>

namespace hmdtrack::detail {

/// The CPUs the calling thread may run on, ascending (Linux: sched_getaffinity); empty where the
/// platform does not say, and then nothing is pinned.
std::vector<int> allowed_cpus();

/// Restricts the calling thread to `cpus` (threads it starts afterwards inherit them); throws Error
/// naming the CPUs and the system's reason when refused. Does nothing where unsupported.
void run_this_thread_on(const std::vector<int>& cpus);

/// "0,2-3"
std::string cpu_list(const std::vector<int>& cpus);

}  // namespace hmdtrack::detail
