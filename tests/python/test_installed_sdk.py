# SPDX-License-Identifier: Apache-2.0
"""The installed C++ SDK as an integrator's build uses it: `cmake --install` of the C++ build, samples/cpp
configured against the install with find_package(hmdtrack), built, and run on the bundled recording — its z
the replay Tracker's, its neutral hold the recording's; and samples/c compiled by the C compiler alone against
the installed C ABI (libhmdtrack_c.so.1), giving the same."""

from __future__ import annotations

import os
import shutil
import subprocess

import hmdtrack
import numpy as np
import pytest
from conftest import REPO

# The C++ build `make test-cpp` configures (the Makefile's test-python builds the library in it first).
BUILD = REPO / os.environ.get("HMDTRACK_CPP_BUILD", "build/cpp")


def cmake(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(["cmake", *args], capture_output=True, text=True, env=env, timeout=300)


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    if not (BUILD / "CMakeCache.txt").exists():
        pytest.fail(f"{BUILD}: no C++ build to install from; `make test-python` (or `make test-cpp`) makes it")
    root = tmp_path_factory.mktemp("sdk")
    # The libraries of these sources, not stale ones.
    built = cmake("--build", str(BUILD), "--target", "hmdtrack", "hmdtrack_c")
    assert built.returncode == 0, built.stdout + built.stderr
    done = cmake("--install", str(BUILD), "--prefix", str(root / "prefix"))
    assert done.returncode == 0, done.stdout + done.stderr
    return root


def integrator_env(**changes) -> dict:
    """The environment without the Makefile's ONNXRUNTIME_ROOT: the package's own default is what is tested."""
    env = {k: v for k, v in os.environ.items() if k != "ONNXRUNTIME_ROOT"}
    env.update(changes)
    return env


def test_the_installed_package_has_the_library_headers_and_cmake_files(installed):
    prefix = installed / "prefix"
    assert (prefix / "lib" / "libhmdtrack.a").is_file()
    assert (prefix / "include" / "hmdtrack" / "hmdtrack.hpp").is_file()
    assert (prefix / "include" / "hmdtrack" / "hmdtrack.h").is_file()
    assert (prefix / "lib" / "libhmdtrack_c.so").resolve().name.startswith("libhmdtrack_c.so.1.")
    soname = subprocess.run(["readelf", "-d", str(prefix / "lib" / "libhmdtrack_c.so.1")], capture_output=True,
                            text=True, check=True).stdout
    assert "Library soname: [libhmdtrack_c.so.1]" in soname
    for name in ("hmdtrackConfig.cmake", "hmdtrackConfigVersion.cmake", "hmdtrackTargets.cmake",
                 "FindOnnxRuntime.cmake", "FindOpenCVCore.cmake"):
        assert (prefix / "lib" / "cmake" / "hmdtrack" / name).is_file(), name


def test_a_program_built_against_the_installed_sdk_tracks_as_the_replay_tracker(installed, real_recording,
                                                                                default_model):
    build = installed / "sample"
    configured = cmake("-S", str(REPO / "samples" / "cpp"), "-B", str(build), "-G", "Ninja",
                       "-DCMAKE_BUILD_TYPE=Release", f"-DCMAKE_PREFIX_PATH={installed / 'prefix'}",
                       env=integrator_env())
    assert configured.returncode == 0, configured.stdout + configured.stderr
    built = cmake("--build", str(build))
    assert built.returncode == 0, built.stdout + built.stderr
    track = str(build / "track")
    run = subprocess.run([track, str(default_model), "--recording", str(real_recording)], capture_output=True,
                         text=True, timeout=120)
    check_track_output(run, real_recording, default_model)
    # Bad arguments and a model that is not there: a usage message, or the SDK's error naming the path.
    usage = subprocess.run([track, str(default_model)], capture_output=True, text=True, timeout=60)
    assert usage.returncode == 2 and usage.stderr.startswith("usage: track MODEL")
    missing = subprocess.run([track, str(installed / "nope"), "--recording", str(real_recording)],
                             capture_output=True, text=True, timeout=60)
    assert missing.returncode == 1 and f"{installed / 'nope'}: not a folder" in missing.stderr


def check_track_output(run: subprocess.CompletedProcess, recording, model) -> None:
    """`track`'s lines (timestamp, hold flag, z) are the replay Tracker's results."""
    assert run.returncode == 0, run.stderr
    rows = [line.split() for line in run.stdout.splitlines()]
    expected = list(hmdtrack.Tracker(str(recording), str(model)))
    assert [int(r[0]) for r in rows] == [e.timestamp for e in expected]
    hold_end = hmdtrack.RecordingReader(str(recording)).neutral_hold_end
    assert [r[1] == "1" for r in rows] == [e.timestamp < hold_end for e in expected]
    # z printed to float precision (9 significant digits): the replay tracker's, as the live tracker's is.
    z = np.array([[float(v) for v in r[2:]] for r in rows])
    np.testing.assert_allclose(z, np.stack([e.z for e in expected]), atol=1e-6)
    assert "neutral hold done" in run.stderr and "headset frames out: 52" in run.stderr


def test_a_c_program_compiled_against_the_installed_c_abi_tracks_as_the_replay_tracker(installed, real_recording,
                                                                                    default_model):
    prefix = installed / "prefix"
    track = installed / "track_c"
    # What a C integrator types: the C compiler, the header, the shared library; no C++ and no CMake.
    compiled = subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror",
                               str(REPO / "samples" / "c" / "track.c"), f"-I{prefix / 'include'}",
                               f"-L{prefix / 'lib'}", "-lhmdtrack_c", f"-Wl,-rpath,{prefix / 'lib'}", "-o", str(track)],
                              capture_output=True, text=True, timeout=120)
    assert compiled.returncode == 0, compiled.stderr
    needed = subprocess.run(["readelf", "-d", str(track)], capture_output=True, text=True, check=True).stdout
    assert "[libhmdtrack_c.so.1]" in needed and "libstdc++" not in needed  # the C++ runtime is the library's
    run = subprocess.run([str(track), str(default_model), "--recording", str(real_recording)], capture_output=True,
                         text=True, timeout=120)
    check_track_output(run, real_recording, default_model)
    missing = subprocess.run([str(track), str(installed / "nope"), "--recording", str(real_recording)],
                             capture_output=True, text=True, timeout=60)
    assert missing.returncode == 1 and f"{installed / 'nope'}: not a folder" in missing.stderr
    assert missing.stderr.startswith("track: hmdtrack_live_create_replay: ")
    usage = subprocess.run([str(track), str(default_model), "--v4l2", "nose=/dev/video0"], capture_output=True,
                           text=True, timeout=60)
    assert usage.returncode == 2 and usage.stderr.startswith("usage: track MODEL")


def test_a_c_only_cmake_project_links_the_c_abi_through_the_package(installed, tmp_path, real_recording,
                                                                    default_model):
    project = tmp_path / "c-project"
    project.mkdir()
    (project / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.20)\n"
        "project(c_user LANGUAGES C)\n"  # no C++ compiler asked for
        "find_package(hmdtrack 0.1 REQUIRED)\n"
        f"add_executable(track \"{REPO / 'samples' / 'c' / 'track.c'}\")\n"
        "set_target_properties(track PROPERTIES C_STANDARD 99)\n"
        "target_link_libraries(track PRIVATE hmdtrack::hmdtrack_c)\n")
    configured = cmake("-S", str(project), "-B", str(tmp_path / "b"), "-G", "Ninja",
                       f"-DCMAKE_PREFIX_PATH={installed / 'prefix'}", env=integrator_env())
    assert configured.returncode == 0, configured.stdout + configured.stderr
    built = cmake("--build", str(tmp_path / "b"))
    assert built.returncode == 0, built.stdout + built.stderr
    run = subprocess.run([str(tmp_path / "b" / "track"), str(default_model), "--recording", str(real_recording)],
                         capture_output=True, text=True, timeout=120)
    check_track_output(run, real_recording, default_model)


def test_an_integrators_own_onnxruntime_root_is_the_one_the_package_looks_in(installed, tmp_path):
    # An ONNXRUNTIME_ROOT without ONNX Runtime: the package does not fall back on the one it was built with, not
    # even in a build folder that found that one before (find_library's cache).
    args = ("-S", str(REPO / "samples" / "cpp"), "-B", str(tmp_path / "b"), "-G", "Ninja",
            f"-DCMAKE_PREFIX_PATH={installed / 'prefix'}")
    assert onnxruntime_found(cmake(*args, env=integrator_env()))
    empty = tmp_path / "no-onnxruntime"
    (empty / "include").mkdir(parents=True)
    (empty / "lib").mkdir()
    configured = cmake(*args, env=integrator_env(ONNXRUNTIME_ROOT=str(empty)))
    assert configured.returncode != 0
    said = " ".join((configured.stdout + configured.stderr).split())  # CMake wraps its messages
    assert f"no ONNX Runtime in ONNXRUNTIME_ROOT={empty} (include/ and lib/ were looked in)" in said, said
    assert "hmdtrack needs OnnxRuntime, which was not found" in said


def test_the_c_library_finds_an_onnxruntime_shipped_beside_it(installed, tmp_path):
    # A program's own RUNPATH does not reach a library's dependencies: the library's does, and it starts with
    # $ORIGIN, so an integrator shipping libhmdtrack_c and libonnxruntime in one folder needs no LD_LIBRARY_PATH.
    library = installed / "prefix" / "lib" / "libhmdtrack_c.so.1"
    dynamic = subprocess.run(["readelf", "-d", str(library)], capture_output=True, text=True, check=True).stdout
    runpath = next(line for line in dynamic.splitlines() if "RUNPATH" in line)
    assert "[$ORIGIN:" in runpath, runpath
    ship = tmp_path / "ship"
    ship.mkdir()
    shutil.copy(library, ship / library.name)
    cache = (BUILD / "CMakeCache.txt").read_text().splitlines()
    ort = next(line.split("=", 1)[1] for line in cache if line.startswith("OnnxRuntime_LIBRARY:"))
    shutil.copy(os.path.realpath(ort), ship / "libonnxruntime.so.1")
    resolved = subprocess.run(["ldd", str(ship / library.name)], capture_output=True, text=True, check=True).stdout
    line = next(line for line in resolved.splitlines() if "libonnxruntime.so.1" in line)
    assert f"=> {ship / 'libonnxruntime.so.1'}" in line, resolved


def onnxruntime_found(configured: subprocess.CompletedProcess) -> str:
    """The library FindOnnxRuntime.cmake reports, from a configure's output."""
    assert configured.returncode == 0, configured.stdout + configured.stderr
    lines = [line for line in configured.stdout.splitlines() if line.startswith("-- ONNX Runtime: ")]
    assert lines, configured.stdout
    return os.path.realpath(lines[0].split()[3])


def test_a_relative_onnxruntime_root_is_read_from_where_cmake_runs(installed, tmp_path):
    # The Makefile's ONNX Runtime, named relative to a folder that is neither source tree: the SDK's own build
    # (a -D on the command line, kept absolute for the re-runs from the build folder) and an integrator's
    # project built against the installed package (the environment variable) both find it there.
    ort = REPO / ".deps" / "onnxruntime"
    if not (ort / "include").is_dir():
        pytest.skip("no .deps/onnxruntime (an ONNX Runtime from elsewhere): nothing to name relatively")
    cwd = tmp_path / "here"
    cwd.mkdir()
    (cwd / "ort").symlink_to(ort)  # "ort" from here; from either source tree, nothing
    relative = "ort"
    expected = os.path.realpath(ort / "lib" / "libonnxruntime.so")

    def run_cmake(*args, env=None):
        return subprocess.run(["cmake", *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=300)

    own = run_cmake("-S", str(REPO), "-B", str(tmp_path / "sdk"), "-G", "Ninja", f"-DONNXRUNTIME_ROOT={relative}",
                    env=integrator_env())
    assert onnxruntime_found(own) == expected
    again = subprocess.run(["cmake", "."], capture_output=True, text=True, env=integrator_env(),
                           cwd=tmp_path / "sdk", timeout=300)
    assert onnxruntime_found(again) == expected
    theirs = run_cmake("-S", str(REPO / "samples" / "cpp"), "-B", str(tmp_path / "b"), "-G", "Ninja",
                       f"-DCMAKE_PREFIX_PATH={installed / 'prefix'}", env=integrator_env(ONNXRUNTIME_ROOT=relative))
    assert onnxruntime_found(theirs) == expected


def test_without_a_root_the_build_finds_a_system_install_laid_out_as_debians(tmp_path):
    # Debian 13's libonnxruntime-dev: the headers in include/onnxruntime/, the library in lib/. A prefix so laid
    # out (CMAKE_PREFIX_PATH standing in for /usr) is what the build finds when no ONNXRUNTIME_ROOT is given.
    ort = REPO / ".deps" / "onnxruntime"
    if not (ort / "include").is_dir():
        pytest.skip("no .deps/onnxruntime to lay out as a system install")
    prefix = tmp_path / "usr"
    (prefix / "include").mkdir(parents=True)
    (prefix / "include" / "onnxruntime").symlink_to(ort / "include")
    (prefix / "lib").mkdir()
    (prefix / "lib" / "libonnxruntime.so").symlink_to(ort / "lib" / "libonnxruntime.so")
    configured = cmake("-S", str(REPO), "-B", str(tmp_path / "sdk"), "-G", "Ninja",
                       f"-DCMAKE_PREFIX_PATH={prefix}", env=integrator_env())
    assert configured.returncode == 0, configured.stdout + configured.stderr
    found = f"-- ONNX Runtime: {prefix}/lib/libonnxruntime.so (headers: {prefix}/include/onnxruntime,"
    assert found in configured.stdout, configured.stdout
