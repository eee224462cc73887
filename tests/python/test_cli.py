# SPDX-License-Identifier: Apache-2.0
"""The command line as a user runs it: a real process, its output and exit status."""

from __future__ import annotations

import os
import subprocess
import sys

import hmdtrack
import numpy as np
import pytest
import reference
from conftest import DEFAULT_MODEL, copy_tree


def hmdtrack_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hmdtrack", *args], capture_output=True, text=True, timeout=120)


def test_version_names_both_libraries():
    p = hmdtrack_cli("--version")
    assert p.returncode == 0
    assert f"hmdtrack {hmdtrack.__version__}" in p.stdout
    assert f"ONNX Runtime {hmdtrack.onnxruntime_version()}" in p.stdout


def test_run_prints_one_row_per_headset_frame_and_a_summary(real_recording, default_model):
    p = hmdtrack_cli("run", "--recording", str(real_recording), "--model", str(default_model))
    assert p.returncode == 0, p.stderr
    rows = [line for line in p.stdout.splitlines() if " z[0:4]= " in line]
    sets = reference.complete_sets(real_recording)
    assert [int(r.split()[0]) for r in rows] == [s["mouth"][0] for s in sets]
    assert "frames in: 172  headset frames out: 52  dropped: 16" in p.stdout
    assert "untrained model" not in p.stderr  # the bundled model is trained
    # ... and runs as it was trained: its eye cameras centred on the recording's neutral hold (its first 0.2 s).
    assert hmdtrack.RecordingReader(str(real_recording)).neutral_hold_end == 1_000_194_444_445
    assert p.stderr.startswith("neutral hold: the recording's, until 1000194444445 ns")
    held = sum(s["mouth"][0] < 1_000_194_444_445 for s in sets)
    assert f"neutral hold done ({held} headset frames)" in p.stderr and 0 < held < len(sets)


def test_run_stops_quietly_when_its_reader_goes_away(real_recording, default_model):
    # `hmdtrack run ... | head`: the looping replay writes until the pipe is closed, then exits as a pipeline's
    # tool does (128 + SIGPIPE), with no traceback, the tracker stopped.
    p = subprocess.Popen([sys.executable, "-m", "hmdtrack", "run", "--recording", str(real_recording), "--model",
                          str(default_model), "--loop"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert " z[0:4]= " in p.stdout.readline()
    p.stdout.close()
    _, err = p.communicate(timeout=60)
    assert p.returncode == 141, err
    assert "Traceback" not in err and "error" not in err


def test_run_says_when_the_model_is_untrained(tmp_path, real_recording):
    pytest.importorskip("torch")
    model = tmp_path / "untrained"
    made = hmdtrack_cli("export", "--init-seed", "0", "--out", str(model))
    assert made.returncode == 0, made.stderr
    assert made.stdout == "" and f"wrote {model}" in made.stderr  # a script's stdout stays its data
    quiet = hmdtrack_cli("export", "--init-seed", "0", "--out", str(tmp_path / "quiet"), "--quiet")
    assert quiet.returncode == 0 and quiet.stdout == "" and quiet.stderr == "", quiet.stderr
    assert (tmp_path / "quiet" / "manifest.json").exists()
    p = hmdtrack_cli("run", "--recording", str(real_recording), "--model", str(model), "--quiet")
    assert p.returncode == 0, p.stderr
    assert "untrained model (random weights)" in p.stderr


def test_run_writes_csv(tmp_path, real_recording, default_model):
    out = tmp_path / "z.csv"
    p = hmdtrack_cli("run", "--recording", str(real_recording), "--model", str(default_model), "--out", str(out),
                     "--quiet")
    assert p.returncode == 0, p.stderr
    lines = out.read_text().splitlines()
    assert lines[0] == "#timestamp [ns]," + ",".join(f"z{i}" for i in range(256))
    table = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    assert table.shape == (52, 257)
    z = np.stack([r.z for r in hmdtrack.Tracker(str(real_recording), str(default_model))])
    np.testing.assert_allclose(table[:, 1:], z, rtol=1e-7, atol=1e-9)  # %.9g keeps float32 exact


def test_deleted_png_fails_naming_file_and_line(tmp_path, real_recording, default_model):
    rec = copy_tree(real_recording, tmp_path / "rec")
    csv = rec / "mav0" / "cam1" / "data.csv"
    victim = csv.read_text().splitlines()[5].split(",")[1]  # line 6
    (rec / "mav0" / "cam1" / "data" / victim).unlink()
    p = hmdtrack_cli("run", "--recording", str(rec), "--model", str(default_model))
    assert p.returncode == 1
    assert f"{csv}:6: image " in p.stderr and victim in p.stderr and "does not exist" in p.stderr
    assert "Traceback" not in p.stderr


def test_garbled_row_fails_naming_file_and_line(tmp_path, real_recording, default_model):
    rec = copy_tree(real_recording, tmp_path / "rec")
    csv = rec / "mav0" / "cam2" / "data.csv"
    lines = csv.read_text().splitlines()
    lines[9] = "12x45," + lines[9].split(",")[1]
    csv.write_text("\n".join(lines) + "\n")
    p = hmdtrack_cli("run", "--recording", str(rec), "--model", str(default_model))
    assert p.returncode == 1
    assert f"{csv}:10: timestamp '12x45' is not a non-negative integer" in p.stderr


def test_corrupt_png_fails_naming_the_image(tmp_path, real_recording, default_model):
    rec = copy_tree(real_recording, tmp_path / "rec")
    png = sorted((rec / "mav0" / "cam0" / "data").iterdir())[2]
    png.write_bytes(png.read_bytes()[:100])
    p = hmdtrack_cli("run", "--recording", str(rec), "--model", str(default_model))
    assert p.returncode == 1
    assert f"{png}: cannot decode image" in p.stderr


def test_tampered_model_is_refused(tmp_path, real_recording, default_model):
    model = copy_tree(default_model, tmp_path / "model")
    A = np.load(model / "regressor_A.npy")
    A[0, 0] += 1.0
    np.save(model / "regressor_A.npy", A)
    p = hmdtrack_cli("run", "--recording", str(real_recording), "--model", str(model))
    assert p.returncode == 1
    assert "regressor_A.npy: sha256 is" in p.stderr


def test_missing_arguments_is_a_usage_error():
    p = hmdtrack_cli("run", "--recording", "x")
    assert p.returncode == 2
    assert "--model" in p.stderr


def test_run_refuses_contradicting_or_doubled_sources_and_negative_threads(real_recording, default_model):
    m = str(default_model)
    for args, message in ((["--recording", str(real_recording), "--v4l2", "mouth=/dev/video0"], "(not both)"),
                          (["--v4l2", "mouth=/dev/video0", "mouth=/dev/video1"],
                           "--v4l2 names mouth twice (/dev/video0 and /dev/video1)"),
                          (["--recording", str(real_recording), "--threads", "-1"], "--threads must be 0")):
        p = hmdtrack_cli("run", *args, "--model", m)
        assert p.returncode == 2 and message in p.stderr, (args, p.stderr)


def test_run_with_a_v4l2_camera_that_is_not_there():
    p = subprocess.run([sys.executable, "-m", "hmdtrack", "run", "--v4l2", "mouth=/dev/hmdtrack-absent0",
                        "eye_left=/dev/hmdtrack-absent1", "eye_right=/dev/hmdtrack-absent2", "--model",
                        str(DEFAULT_MODEL)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 1
    assert "/dev/hmdtrack-absent0: no such camera" in p.stderr


def test_dump_inputs_writes_what_the_encoder_sees(tmp_path, real_recording, default_model):
    out = tmp_path / "inputs"
    p = subprocess.run([sys.executable, "-m", "hmdtrack", "run", "--recording", str(real_recording), "--model",
                        str(default_model), "--quiet", "--dump-inputs", str(out)], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    files = sorted(out.glob("*.npy"))
    assert len(files) == 3 * 52
    first = sorted(out.glob("*_mouth.npy"))[0]
    x = np.load(first)
    assert x.shape == (1, 1, 64, 64) and x.dtype == np.float32
    # The encoder given these tensors gives the tracker's z.
    t = int(first.name.split("_")[0])
    package = hmdtrack.ModelPackage.load(str(default_model))
    enc = hmdtrack.Encoder(package)
    mu, _ = enc.run(*(np.load(out / f"{t}_{r}.npy")[0, 0] for r in hmdtrack.ROLES))
    result = next(r for r in hmdtrack.Tracker(str(real_recording), str(default_model)) if r.timestamp == t)
    np.testing.assert_allclose(mu, result.y, atol=1e-6)


def test_devices_lists_no_camera_on_a_machine_without_one():
    import glob
    import json

    p = subprocess.run([sys.executable, "-m", "hmdtrack", "devices", "--json"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    report = json.loads(p.stdout)
    found = report["v4l2"]
    assert isinstance(found, list) and len(found) <= len(glob.glob("/dev/video*"))
    assert isinstance(report["oak"], list)  # depthai is installed here (requirements/dev.txt)
    text = subprocess.run([sys.executable, "-m", "hmdtrack", "devices"], capture_output=True, text=True, timeout=60)
    assert text.returncode == 0 and ("no OAK devices" in text.stdout) == (not report["oak"]), text.stdout


def test_run_places_the_inference_thread_as_told(real_recording, default_model):
    ok = hmdtrack_cli("run", "--recording", str(real_recording), "--model", str(default_model), "--threads", "1",
                      "--inference-cpu", "none", "--quiet")
    assert ok.returncode == 0, ok.stderr
    for bad in ("-3", "first"):
        p = hmdtrack_cli("run", "--recording", str(real_recording), "--model", str(default_model),
                         "--inference-cpu", bad)
        assert p.returncode == 2 and "expected auto, none or a CPU number" in p.stderr, p.stderr
    beyond = str(max(os.sched_getaffinity(0)) + 1)
    p = hmdtrack_cli("run", "--recording", str(real_recording), "--model", str(default_model),
                     "--inference-cpu", beyond)
    assert p.returncode != 0 and f"inference_cpu {beyond} is not among the CPUs" in p.stderr, p.stderr
