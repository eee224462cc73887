// SPDX-License-Identifier: Apache-2.0
#pragma once

namespace hmdtrack::detail {

/// Names the calling thread for top -H, perf and gdb (Linux: at most 15 characters; elsewhere nothing).
void name_this_thread(const char* name);

}  // namespace hmdtrack::detail
