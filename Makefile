# SPDX-License-Identifier: Apache-2.0
# The two commands of the README: `make demo` and `make test`. Each does all set-up it needs on a
# fresh Debian 12 machine (system packages, .venv, ONNX Runtime SDK, the build), and skips what is
# already done.
SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV      := .venv
PY        := $(VENV)/bin/python
PIP       := $(PY) -m pip --disable-pip-version-check -q
ORT_ROOT  := $(CURDIR)/.deps/onnxruntime
BUILD     := build
JOBS      ?= $(shell nproc)
export ONNXRUNTIME_ROOT ?= $(ORT_ROOT)

# Debian packages. The runtime set builds and runs the SDK; PyTorch (python3-torch, CPU, with
# OpenBLAS so it does not fall back to the reference BLAS) is only for models/ and the tests.
APT_RUNTIME := cmake ninja-build g++ make pkg-config libssl-dev libyaml-cpp-dev \
  libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev libgtest-dev \
  python3 python3-venv python3-dev
APT_MODELS  := python3-torch libopenblas0
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

SOURCES := $(shell find sdk bindings models/hmdtrack_models calibration/hmdtrack_calibration cmake -type f \( -name '*.cpp' -o -name '*.hpp' -o -name '*.py' -o -name 'CMakeLists.txt' -o -name '*.cmake' \) 2>/dev/null) CMakeLists.txt pyproject.toml bindings/python/stub_patterns.txt

.PHONY: help setup setup-runtime demo demo-calibration test test-cpp test-python test-asan test-tsan lint clean

help:
	@echo "make demo       track the bundled recording with the bundled model (does all set-up)"
	@echo "make test       the whole test suite: C++ (ctest) and Python (pytest), and lint"
	@echo "make test-asan  the C++ tests under AddressSanitizer + UndefinedBehaviorSanitizer"
	@echo "make test-tsan  the threaded pipeline's C++ tests under ThreadSanitizer"
	@echo "make setup      only the set-up (idempotent)"

# --- set-up ---------------------------------------------------------------------------------------
.deps/apt-%.stamp:
	@mkdir -p .deps
	@pkgs="$(if $(filter models,$*),$(APT_MODELS),$(APT_RUNTIME))"; \
	missing=$$(for p in $$pkgs; do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q '^install ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "apt-get install:" $$missing; \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends $$missing; \
	fi
	@touch $@

$(VENV)/.stamp-venv: .deps/apt-runtime.stamp
	@# --system-site-packages: Debian's python3-torch is visible inside the venv.
	[ -x $(PY) ] || /usr/bin/python3 -m venv --system-site-packages $(VENV)
	$(PIP) install pip==24.3.1
	@touch $@

$(VENV)/.stamp-runtime: $(VENV)/.stamp-venv requirements/runtime.txt requirements/build.txt
	$(PIP) install -r requirements/runtime.txt -r requirements/build.txt
	@touch $@

$(VENV)/.stamp-dev: $(VENV)/.stamp-runtime requirements/dev.txt .deps/apt-models.stamp
	$(PIP) install -r requirements/dev.txt
	@touch $@

$(ORT_ROOT)/include/onnxruntime_c_api.h: $(VENV)/.stamp-runtime scripts/fetch-onnxruntime.sh
	scripts/fetch-onnxruntime.sh $(PY) $(ORT_ROOT)
	@touch $@

$(VENV)/.stamp-hmdtrack: $(VENV)/.stamp-runtime $(ORT_ROOT)/include/onnxruntime_c_api.h $(SOURCES)
	@echo "building and installing the hmdtrack Python package (C++ core included)"
	$(PIP) install --no-build-isolation --no-deps .
	@touch $@

setup-runtime: $(VENV)/.stamp-hmdtrack
setup: setup-runtime $(VENV)/.stamp-dev

# --- the two commands -----------------------------------------------------------------------------
demo: setup-runtime
	$(VENV)/bin/hmdtrack --version
	$(VENV)/bin/hmdtrack run --recording tests/fixtures/sim-real --model models/default

test: setup lint test-cpp test-python

# The headset calibration tool end to end (docs/calibration.md): intrinsics from a longer simulated
# board session, extrinsics and the report on the bundled one, synthetic headset views rendered from
# a simulated rig through the calibration just made.
DEMO_CAL := $(BUILD)/demo-calibration
demo-calibration: setup-runtime
	rm -rf $(DEMO_CAL) && mkdir -p $(DEMO_CAL)
	$(VENV)/bin/hmdtrack simulate --out $(DEMO_CAL)/board-session --calibration-board --rig 2 --rig-size 640x480 \
		--size 200x200 --frames 90 --fps 6 --seed 102 --quiet
	for cam in mouth eye_left eye_right; do \
		$(VENV)/bin/hmdtrack calibrate intrinsics --recording $(DEMO_CAL)/board-session --camera $$cam \
			--out $(DEMO_CAL)/intrinsics-$$cam.json || exit 1; done
	$(VENV)/bin/hmdtrack calibrate extrinsics --recording tests/fixtures/sim-calibration \
		--intrinsics mouth=$(DEMO_CAL)/intrinsics-mouth.json --intrinsics eye_left=$(DEMO_CAL)/intrinsics-eye_left.json \
		--intrinsics eye_right=$(DEMO_CAL)/intrinsics-eye_right.json \
		--out $(DEMO_CAL)/headset.yaml --report $(DEMO_CAL)/report --poses-out $(DEMO_CAL)/poses
	$(VENV)/bin/hmdtrack simulate --out $(DEMO_CAL)/face-session --rig 6 --rig-size 640x480 --size 200x200 \
		--frames 3 --seed 102 --quiet
	$(VENV)/bin/hmdtrack calibrate render-synthetic --recording $(DEMO_CAL)/face-session \
		--calibration $(DEMO_CAL)/headset.yaml --out $(DEMO_CAL)/synthetic --overlay $(DEMO_CAL)/overlay
	@echo "report: $(DEMO_CAL)/report/index.html  overlays: $(DEMO_CAL)/overlay/"

# --- parts ----------------------------------------------------------------------------------------
$(BUILD)/cpp/build.ninja: CMakeLists.txt $(ORT_ROOT)/include/onnxruntime_c_api.h
	cmake -S . -B $(BUILD)/cpp -G Ninja -DCMAKE_BUILD_TYPE=Release -DONNXRUNTIME_ROOT=$(ONNXRUNTIME_ROOT)

test-cpp: $(BUILD)/cpp/build.ninja
	cmake --build $(BUILD)/cpp -j $(JOBS)
	ctest --test-dir $(BUILD)/cpp --output-on-failure -j $(JOBS)

# tests/python/test_installed_sdk.py installs the C++ library from $(BUILD)/cpp: it is built first.
test-python: setup $(BUILD)/cpp/build.ninja
	cmake --build $(BUILD)/cpp -j $(JOBS) --target hmdtrack hmdtrack_c
	HMDTRACK_CPP_BUILD=$(BUILD)/cpp $(PY) -m pytest -q

lint: $(VENV)/.stamp-dev
	$(VENV)/bin/ruff check .

test-asan: setup
	cmake -S . -B $(BUILD)/asan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DONNXRUNTIME_ROOT=$(ONNXRUNTIME_ROOT) \
	  -DHMDTRACK_SANITIZE="address;undefined"
	cmake --build $(BUILD)/asan -j $(JOBS)
	ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
	  ctest --test-dir $(BUILD)/asan --output-on-failure -j $(JOBS)

# ThreadSanitizer over the tests of what runs on several threads (frame pool, queues, sources, the
# live tracker). ONNX Runtime itself is not instrumented; its thread pool is kept to the calling thread
# (intra-op threads 1) so that what TSan sees is ours.
test-tsan: setup
	cmake -S . -B $(BUILD)/tsan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DONNXRUNTIME_ROOT=$(ONNXRUNTIME_ROOT) \
	  -DHMDTRACK_SANITIZE="thread"
	cmake --build $(BUILD)/tsan -j $(JOBS)
	HMDTRACK_TEST_ORT_THREADS=1 TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1:suppressions=$(CURDIR)/tests/cpp/tsan.supp \
	  $(BUILD)/tsan/tests/cpp/hmdtrack_tests --gtest_filter='FramePool*:BoundedQueue*:LiveTracker*:PushSource*:V4l2*:Sync*:Recorder*'
	TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1:suppressions=$(CURDIR)/tests/cpp/tsan.supp \
	  $(BUILD)/tsan/tests/cpp/hmdtrack_c_tests --gtest_filter='CApi.Pushed*:CApi.AReplayed*:CApi.BadPushes*:CApi.ALive*:CApi.Stats*'

clean:
	rm -rf $(BUILD)
