// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief Everything in the public C++ API.
#pragma once

#include "hmdtrack/encoder.hpp"
#include "hmdtrack/error.hpp"
#include "hmdtrack/frame.hpp"
#include "hmdtrack/headset_calibration.hpp"
#include "hmdtrack/headset_frames.hpp"
#include "hmdtrack/image.hpp"
#include "hmdtrack/live_tracker.hpp"
#include "hmdtrack/model_package.hpp"
#include "hmdtrack/preprocess.hpp"
#include "hmdtrack/queue.hpp"
#include "hmdtrack/recorder.hpp"
#include "hmdtrack/recording.hpp"
#include "hmdtrack/source.hpp"
#include "hmdtrack/sync.hpp"
#include "hmdtrack/tracker.hpp"
#include "hmdtrack/types.hpp"
#include "hmdtrack/v4l2_source.hpp"
#include "hmdtrack/version.hpp"
