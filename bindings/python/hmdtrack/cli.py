# SPDX-License-Identifier: Apache-2.0
"""hmdtrack: headset face tracking (Lombardi et al. 2018, §5.1) — replay and live tracking, recording, the headset
simulator, training, export and evaluation of the encoder, and the headset calibration. Each command wraps the C++
core; `hmdtrack COMMAND --help` says more, README.md and docs/ the rest."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

from . import ROLES, Error, HeadsetCalibration, LiveTracker, ModelPackage, onnxruntime_version, version
from .dispatch import results

PREVIEW_DIMS = 4  # z values shown per row by `run`


def _cpu_arg(text: str) -> int | None:
    """--inference-cpu: auto (None), none (-1) or a CPU number."""
    if text == "auto":
        return None
    if text == "none":
        return -1
    try:
        cpu = int(text)
    except ValueError:
        cpu = -1
    if cpu < 0:
        raise argparse.ArgumentTypeError(f"expected auto, none or a CPU number, got {text!r}")
    return cpu


_CPU_HELP = ("the CPU the inference thread runs on, alone among the tracker's threads: auto (the last CPU when "
             "ONNX Runtime runs on one thread), none (the OS places every thread) or a CPU number")


def _size(text: str, option: str, command: str) -> tuple[int, int] | None:
    """WIDTHxHEIGHT, or None after saying what was wrong."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        print(f"hmdtrack {command}: {option} must be WIDTHxHEIGHT, got {text!r}", file=sys.stderr)
        return None
    return width, height


def _pairs(items: list[str], option: str, what: str, command: str) -> dict[str, str] | None:
    """ROLE=VALUE items as a dict, or None after saying which item was not one."""
    out = {}
    for item in items:
        role, sep, value = item.partition("=")
        if not sep:
            print(f"hmdtrack {command}: {option} expects ROLE={what}, got {item!r}", file=sys.stderr)
            return None
        if role in out:
            print(f"hmdtrack {command}: {option} names {role} twice ({out[role]} and {value})", file=sys.stderr)
            return None
        out[role] = value
    return out


def _v4l2_cameras(args: argparse.Namespace, command: str) -> list[dict] | None:
    """The --v4l2 cameras as LiveTracker.v4l2 and Recorder.v4l2 take them, or None after saying what was wrong."""
    size = _size(args.v4l2_size, "--v4l2-size", command)
    devices = _pairs(args.v4l2, "--v4l2", "DEVICE", command)
    if size is None or devices is None:
        return None
    return [{"device": device, "role": role, "width": str(size[0]), "height": str(size[1]),
             "format": args.v4l2_format, "rate_hz": str(args.v4l2_fps)} for role, device in devices.items()]


def _trained_on_whole_images(model: Path) -> bool:
    """Whether a package's encoder was trained on its cameras' whole images: every package `hmdtrack export` writes
    (hmdtrack train takes the recordings' frames uncropped, hmdtrack_models.data)."""
    import json

    try:
        manifest = json.loads((Path(model) / "manifest.json").read_text())
    except (OSError, ValueError):
        return False  # the tracker read it; an unreadable one was refused before this
    return (manifest.get("producer") or {}).get("tool") == "hmdtrack_models.export"


def _run(args: argparse.Namespace) -> int:
    osc = None
    if args.osc is not None:
        host, sep, port = args.osc.rpartition(":")
        if not sep or not port.isdigit():
            print(f"hmdtrack run: --osc expects HOST:PORT, got {args.osc!r}", file=sys.stderr)
            return 2
        osc = (host or "127.0.0.1", int(port))
    common = {"intra_op_threads": args.threads, "int8": args.int8, "osc": osc, "provider": args.provider,
              "inference_cpu": args.inference_cpu, "session_horizon": args.session_horizon,
              "csv": None if args.out is None else str(args.out),
              "calibration": None if args.calibration is None else str(args.calibration)}
    if args.neutral_hold < 0:
        print(f"hmdtrack run: --neutral-hold must not be negative, got {args.neutral_hold:g}", file=sys.stderr)
        return 2
    if (args.recording is None) == (not args.v4l2):
        both = " (not both)" if args.v4l2 else ""
        print(f"hmdtrack run: give --recording DIR or --v4l2 ROLE=DEVICE ...{both}", file=sys.stderr)
        return 2
    if args.threads < 0:
        print(f"hmdtrack run: --threads must be 0 (ONNX Runtime's own count) or more, got {args.threads}",
              file=sys.stderr)
        return 2
    if args.dump_inputs is not None:
        if args.recording is None:
            print("hmdtrack run: --dump-inputs works on a --recording", file=sys.stderr)
            return 2
        _dump_inputs(args)
    if args.v4l2:
        cameras = _v4l2_cameras(args, "run")
        if cameras is None:
            return 2
        tracker = LiveTracker.v4l2(cameras, str(args.model), **common)
        args.realtime = True
    else:
        tracker = LiveTracker.replay(str(args.recording), str(args.model), realtime=args.realtime, speed=args.speed,
                                     loop=args.loop, **common)
    if not tracker.model_trained:
        print(f"note: model '{tracker.model_name}' is an untrained model (random weights): z is not meaningful yet",
              file=sys.stderr)
    if args.calibration is not None:
        cropped = HeadsetCalibration.load(str(args.calibration)).crops
        uncropped = [r for r in ROLES if r not in cropped]
        print(f"crop boxes from {args.calibration}: {', '.join(cropped)}"
              + (f" ({', '.join(uncropped)}: the whole image; the file has no box for it)" if uncropped else ""),
              file=sys.stderr)
    if args.calibration is not None and _trained_on_whole_images(args.model):
        print(f"note: model '{tracker.model_name}' was trained by hmdtrack train, on each camera's whole image; the "
              f"crop boxes of {args.calibration} show it another view of the face, which it was not trained for (run "
              f"it without --calibration; docs/calibration.md, the crop box)", file=sys.stderr)
    referenced = tracker.session_reference
    if referenced and args.recording and tracker.source_neutral_hold_end is not None:
        print(f"neutral hold: the recording's, until {tracker.source_neutral_hold_end} ns (metadata "
              f"neutral_hold_end_ns), the reference of {', '.join(referenced)}", file=sys.stderr)
    elif referenced and args.recording:
        print(f"note: model '{tracker.model_name}' centres {', '.join(referenced)} on a neutral hold, which this "
              f"recording does not have (metadata neutral_hold_end_ns): they are centred on the session's mean, "
              f"which the model was not trained for (docs/tracker.md, \"Neutral hold\")", file=sys.stderr)
    if referenced and args.v4l2 and args.neutral_hold > 0:
        print(f"hold a neutral face for {args.neutral_hold:g} s: relax it and look straight ahead", file=sys.stderr)
    elif referenced and args.v4l2:
        print(f"note: model '{tracker.model_name}' centres {', '.join(referenced)} on a neutral hold and "
              f"--neutral-hold is 0: they are centred on the session's mean, which the model was not trained for",
              file=sys.stderr)
    started = time.perf_counter()
    last_line, count, latencies = started, 0, []
    # The hold lasts --neutral-hold seconds of the cameras' time from the first headset frame (cameras may take
    # a while to start); the results say which frames were the hold's, a replayed recording's hold too.
    if args.v4l2 and args.neutral_hold > 0:
        tracker.hold_neutral_for(args.neutral_hold)
    held, told_hold_done = 0, not referenced  # for a model without a reference a hold means nothing
    tracker.start()
    try:
        for result in results(tracker, 1.0):
            if result.neutral_hold:
                held += 1
            elif held and not told_hold_done:
                print(f"neutral hold done ({held} headset frames)", file=sys.stderr)
                told_hold_done = True
            count += 1
            latencies.append(result.latency_ns / 1e6)
            if not args.quiet:
                preview = " ".join(f"{v:+.4f}" for v in result.z[:PREVIEW_DIMS])
                print(f"{result.timestamp} z[0:{PREVIEW_DIMS}]= {preview}")
            elif args.realtime and time.perf_counter() - last_line >= 1.0:
                # A live line: rate and capture-to-z latency over the last second.
                now = time.perf_counter()
                recent = sorted(latencies)
                print(f"\r{count / (now - started):6.1f} Hz  latency p50 {recent[len(recent) // 2]:.2f} ms  "
                      f"p99 {recent[int(0.99 * (len(recent) - 1))]:.2f} ms  results {count}", end="",
                      file=sys.stderr, flush=True)
                last_line, latencies = now, []
    finally:
        tracker.stop()
    elapsed = time.perf_counter() - started
    s = tracker.stats
    sync = s["sync"]
    dropped = sum(sync["unmatched"]) + sum(sync["out_of_order"]) + sum(sync["flushed"]) + s["capture_dropped"]
    rate = s["results"] / elapsed if elapsed > 0 else 0.0
    mode = "real-time replay" if args.realtime else "deterministic replay"
    if args.quiet and args.realtime:
        print(file=sys.stderr)
    print(
        f"frames in: {s['frames_in']}  headset frames out: {s['results']}  dropped: {dropped} "
        f"(unmatched {sync['unmatched']}, out of order {sync['out_of_order']}, left at end {sync['flushed']}, "
        f"pipeline behind {s['capture_dropped']})  max skew: {sync['max_abs_skew_ns'] / 1e6:.3f} ms  "
        f"rate: {rate:.1f} Hz ({mode})",
        file=sys.stderr if args.quiet else sys.stdout,
    )
    return 0


def _dump_inputs(args: argparse.Namespace) -> None:
    """The encoder's input tensors of every headset frame, as .npy [1, 1, H, W] float32 per role, named
    TIMESTAMP_ROLE.npy: made by the same C++ sync and preprocessing the tracker runs."""
    import numpy as np

    from . import HeadsetFrames

    package = ModelPackage.load(str(args.model))
    out = Path(args.dump_inputs)
    out.mkdir(parents=True, exist_ok=True)
    frames = HeadsetFrames(str(args.recording), package.inputs,
                           calibration=None if args.calibration is None else str(args.calibration))
    n = 0
    for frame in frames:
        for role, tensor in frame["inputs"].items():
            np.save(out / f"{frame['timestamp']}_{role}.npy", tensor[None, None].astype(np.float32))
        n += 1
    print(f"wrote the encoder inputs of {n} headset frames to {out}", file=sys.stderr)


def _models(command: str, module: str, needs: str = "PyTorch"):
    """hmdtrack_models.<module>, or None once the user is told what is missing (torch is optional)."""
    import importlib

    try:
        return importlib.import_module(f"hmdtrack_models.{module}")
    except ImportError as e:
        print(f"hmdtrack {command} needs {needs} (pip install 'hmdtrack[models]'): {e}", file=sys.stderr)
        return None


def _export(args: argparse.Namespace) -> int:
    export = _models("export", "export", "PyTorch and onnx")
    return 2 if export is None else export.export_main(args)


def _train(args: argparse.Namespace) -> int:
    training = _models("train", "train")
    if training is None:
        return 2
    # The options given, by TrainConfig's field names: TrainConfig has the defaults, the parser none.
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(training.TrainConfig) if hasattr(args, f.name)}
    given.update(real=[str(p) for p in given.get("real", [])], synthetic=[str(p) for p in args.synthetic],
                 out=str(args.out))
    config = training.TrainConfig(**given)
    try:
        path = training.train(config, resume=args.resume, progress=not args.quiet)
    except (ValueError, training.DivergedError) as e:
        message = str(e) if str(e).startswith("train: ") else f"train: {e}"  # training's own say "train: "
        print(f"hmdtrack {message}", file=sys.stderr)
        return 1 if isinstance(e, training.DivergedError) else 2
    if not args.quiet:
        print(f"wrote {path}", file=sys.stderr)
    return 0


def _eval(args: argparse.Namespace) -> int:
    import json

    from hmdtrack_models.evaluate import evaluate, evaluate_recordings

    models, recordings = [str(m) for m in args.model], [str(r) for r in args.recording]
    if len(recordings) == 1:
        report = evaluate(models, recordings[0], int8=args.int8)
        reports = [report]
    else:
        report = evaluate_recordings(models, recordings, int8=args.int8)
        reports = report["recordings"]
    if args.json:
        print(json.dumps(report))
        return 0
    sections = [(f"{rep['recording']} ({rep['domain']}): {rep['frames']} frames", rep) for rep in reports]
    if len(reports) > 1:
        sections.append((f"mean over {len(reports)} recordings ({report['frames']} frames)", report))
    for title, rep in sections:
        print(title)
        for m in rep["models"]:
            print(f"  {m['path']} ({m['encoder']}): r2 {m['r2']:.4f}  nmse {m['nmse']:.4f}  "
                  f"per-dim r2 median {m['per_dim_r2_median']:.4f}")
    return 0


def _record(args: argparse.Namespace) -> int:
    import json

    from . import Recorder

    sources = [args.recording is not None, bool(args.v4l2), bool(args.oak)]
    if sum(sources) != 1:
        print("hmdtrack record: give one of --recording DIR, --v4l2 ROLE=DEVICE ... or --oak ROLE=SOCKET ...",
              file=sys.stderr)
        return 2
    if args.seconds is not None and not args.seconds > 0:
        print(f"hmdtrack record: --seconds must be positive, got {args.seconds:g}", file=sys.stderr)
        return 2
    live = args.recording is None
    if live and args.seconds is None:
        print("note: recording until Ctrl-C (--seconds S stops after S seconds)", file=sys.stderr)
    hold = args.neutral_hold
    if hold is None and live:
        hold = 1.0  # a live session opens with the wearer's hold, as `hmdtrack run --v4l2` asks for one
    if hold is not None and hold < 0:
        print(f"hmdtrack record: --neutral-hold must not be negative, got {hold:g}", file=sys.stderr)
        return 2
    common = {"neutral_hold": hold or None, "domain": "real", "headset_id": args.headset_id,
              "calibration": None if args.calibration is None else str(args.calibration)}
    feeder = pipeline = None
    try:
        if args.recording is not None:
            # The original's domain, headset id and cameras' calibration carry over unless given.
            recorder = Recorder.replay(str(args.recording), str(args.out), realtime=args.realtime,
                                       metadata={"recorded_from": f"replay of {args.recording}"},
                                       **{**common, "domain": None, "headset_id": args.headset_id or None})
        elif args.v4l2:
            cameras = _v4l2_cameras(args, "record")
            if cameras is None:
                return 2
            recorder = Recorder.v4l2(cameras, str(args.out),
                                     metadata={"recorded_from": "v4l2 " + " ".join(args.v4l2)}, **common)
        else:
            from .oak import OakFeeder, open_oak

            size, sockets = _size(args.oak_size, "--oak-size", "record"), _pairs(args.oak, "--oak", "SOCKET", "record")
            if size is None or sockets is None:
                return 2
            cameras = [{"role": role, "width": str(size[0]), "height": str(size[1]), "rate_hz": str(args.oak_fps)}
                       for role in sockets]
            pipeline, queues = open_oak(sockets, size[0], size[1], args.oak_fps)
            try:
                recorder = Recorder.push_source(cameras, str(args.out), lossless=False,
                                                metadata={"recorded_from": "oak " + " ".join(args.oak)}, **common)
            except BaseException:
                pipeline.stop()
                raise
            feeder = OakFeeder(recorder, queues)
    except ImportError as e:
        print(f"hmdtrack record: {e}", file=sys.stderr)
        return 1
    if live and hold:
        print(f"hold a neutral face for {hold:g} s: relax it and look straight ahead", file=sys.stderr)
    started = time.monotonic()
    recorder.start()
    if feeder is not None:
        feeder.start()
    try:
        # wait() raises what makes the recording fail (a full disk): it does not go on unwritten.
        while not recorder.wait(0.5):
            if args.seconds is not None and time.monotonic() - started >= args.seconds:
                break
            if not args.quiet and not args.json:
                s = recorder.stats
                print(f"\r{time.monotonic() - started:6.1f} s  frames {s['written']}  dropped {s['dropped']}", end="",
                      file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        if feeder is not None:
            feeder.stop()
        if feeder is not None and feeder.error is not None:
            recorder.abandon()  # the capture went wrong: no hmdtrack.yaml, the recording is refused as incomplete
        else:
            recorder.stop()  # raises what made the recording fail, the recording then left incomplete
        if pipeline is not None:
            pipeline.stop()
    if feeder is not None:
        feeder.join(0.0)  # raises what stopped the feeding, if something did
    s = recorder.stats
    if args.json:
        print(json.dumps({"recording": str(args.out), **s}))
    else:
        if not args.quiet:
            print(file=sys.stderr)
        print(f"wrote {args.out}: {s['written']} frames ({', '.join(map(str, s['written_by_camera']))} by camera), "
              f"dropped {s['dropped']}, out of order {s['out_of_order']}", file=sys.stderr)
    return 0


def _devices(args: argparse.Namespace) -> int:
    import glob
    import json

    from ._core import v4l2_devices

    found = v4l2_devices(sorted(glob.glob("/dev/video*"), key=lambda p: (len(p), p)))
    oak = _oak_devices()
    if args.json:
        print(json.dumps({"v4l2": found, "oak": oak}))
        return 0
    if not found:
        print("no V4L2 capture devices (/dev/video*)")
    for d in found:
        print(f"{d['path']}: {d['card']} ({d['driver']}, {d['bus']})")
        for f in d["formats"]:
            sizes = " ".join(f"{w}x{h}" for w, h in f["sizes"]) or "(sizes not listed)"
            print(f"  {f['fourcc']:4s} {f['description']}: {sizes}")
    if oak is None:
        print("OAK devices: not looked for (depthai is not installed: pip install 'hmdtrack[oak]')")
    elif not oak:
        print("no OAK devices (depthai)")
    for d in oak or []:
        print(f"OAK {d['id']}: {d['name']} ({d['platform']}, {d['protocol']}, {d['state']})")
    return 0


def _oak_devices() -> list[dict] | None:
    """The OAK devices depthai finds (samples/python/oak_capture.py); None when depthai is not installed."""
    try:
        from .oak import devices
    except ImportError:
        return None
    return devices()


def _bench(args: argparse.Namespace) -> int:
    from .bench import bench_main

    for what, path in (("--model", args.model), ("--recording", args.recording)):
        if not Path(path).exists():
            print(f"hmdtrack bench: {what} {path} does not exist (the defaults are the repository's bundled "
                  f"model and recording; run from its root or name them)", file=sys.stderr)
            return 2
    return bench_main(args)


def _translate(args: argparse.Namespace) -> int:
    translation = _models("translate", "translate")
    if translation is None:
        return 2
    print(f"wrote {translation.translate(args.model, args.recording, args.out, args.frames)}", file=sys.stderr)
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from hmdtrack_models.sim.session import SessionConfig, simulate

    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
        rig_width, rig_height = (int(v) for v in args.rig_size.lower().split("x"))
    except ValueError:
        print(f"hmdtrack simulate: --size and --rig-size must be WIDTHxHEIGHT, got {args.size!r}, {args.rig_size!r}",
              file=sys.stderr)
        return 2
    config = SessionConfig(out=args.out, domain=args.domain, frames=args.frames, seed=args.seed,
                           identity=args.identity, slip_mm=args.slip_mm, slip_deg=args.slip_deg,
                           drop_rate=args.drop_rate, fps=args.fps, width=width, height=height, clean=args.clean,
                           headset_light=tuple(args.headset_light), neutral_hold_s=args.neutral_hold,
                           workers=args.workers, progress=not args.quiet, rig=args.rig,
                           calibration_board=args.calibration_board, rig_width=rig_width, rig_height=rig_height)
    try:
        config.validate()
    except ValueError as e:
        print(f"hmdtrack simulate: {e}", file=sys.stderr)
        return 2
    simulate(config)
    if not args.quiet:
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hmdtrack", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="store_true", help="print hmdtrack and ONNX Runtime versions")
    sub = parser.add_subparsers(dest="command")

    run = sub.add_parser("run", help="track a recording: one z per headset frame")
    run.add_argument("--recording", type=Path, help="recording folder (docs/recording-format.md)")
    run.add_argument("--v4l2", nargs="+", metavar="ROLE=DEVICE",
                     help="live V4L2 cameras instead, e.g. mouth=/dev/video0 eye_left=/dev/video2 "
                          "eye_right=/dev/video4")
    run.add_argument("--v4l2-size", default="400x400", help="V4L2 capture size WIDTHxHEIGHT")
    run.add_argument("--v4l2-format", default="gray8", choices=("gray8", "gray16", "yuyv"),
                     help="--v4l2: the cameras' pixel format (yuyv: its Y plane is tracked)")
    run.add_argument("--v4l2-fps", type=float, default=90.0, help="--v4l2: the frame rate asked of the cameras")
    run.add_argument("--model", type=Path, required=True, help="model package folder (docs/model-package.md)")
    run.add_argument("--out", type=Path, help="write '#timestamp [ns],z0..' rows to this CSV file")
    run.add_argument("--threads", type=int, default=0, help="ONNX Runtime intra-op threads (0: its default)")
    run.add_argument("--inference-cpu", type=_cpu_arg, default=None, metavar="auto|none|N", help=_CPU_HELP)
    run.add_argument("--realtime", action="store_true",
                     help="pace the replay by its timestamps, like live cameras (frames may drop); default: "
                          "deterministic, every frame at the pipeline's pace")
    run.add_argument("--speed", type=float, default=1.0, help="real-time replay speed factor")
    run.add_argument("--loop", action="store_true", help="start the recording over at its end (Ctrl-C stops)")
    run.add_argument("--osc", metavar="HOST:PORT", help="send z and status as OSC messages over UDP (docs/tracker.md)")
    run.add_argument("--int8", action="store_true", help="run the package's int8 encoder")
    run.add_argument("--provider", default="cpu", choices=("cpu", "cuda", "tensorrt", "openvino", "xnnpack"),
                     help="ONNX Runtime execution provider; falls back to cpu (and says why) when unavailable")
    run.add_argument("--dump-inputs", type=Path, metavar="DIR",
                     help="also write every headset frame's encoder input tensors as .npy (what the encoder sees)")
    run.add_argument("--calibration", type=Path,
                     help="headset calibration file: each camera's crop box (docs/calibration.md)")
    run.add_argument("--session-horizon", type=int, default=0, metavar="N",
                     help="a session-normalized model's statistics forget exponentially, each new frame weighing "
                          "1/(N+1) once N are in (0: every frame since the session began alike)")
    run.add_argument("--neutral-hold", type=float, default=1.0, metavar="SECONDS",
                     help="--v4l2: the first SECONDS of the cameras' time are the wearer's neutral hold (face "
                          "relaxed, looking straight ahead), the session reference of a model that has one (0: none; "
                          "a --recording's own hold is in its metadata; docs/tracker.md)")
    run.add_argument("--quiet", action="store_true", help="no per-frame rows on stdout")
    run.set_defaults(func=_run)

    sim = sub.add_parser("simulate", help="write a simulated headset recording with ground truth")
    sim.add_argument("--out", type=Path, required=True, help="recording folder to create")
    sim.add_argument("--domain", choices=("real", "synthetic"), default="real",
                     help="real: headset IR cameras; synthetic: rendered from the capture rig (paper §5.1)")
    sim.add_argument("--frames", type=int, default=900, help="frames per camera (default 900)")
    sim.add_argument("--seed", type=int, default=0, help="expression sequence, slip, noise and artifacts")
    sim.add_argument("--identity", type=int, default=0, help="which simulated person")
    sim.add_argument("--slip-mm", type=float, default=2.0, help="largest headset slip, translation")
    sim.add_argument("--slip-deg", type=float, default=1.0, help="largest headset slip, rotation")
    sim.add_argument("--drop-rate", type=float, help="fraction of frames lost per camera (default 0.002 real)")
    sim.add_argument("--fps", type=float, default=90.0, help="the cameras' frame rate (default 90)")
    sim.add_argument("--size", default="400x400", help="camera resolution WIDTHxHEIGHT")
    sim.add_argument("--clean", action="store_true", help="no capture artifacts (jitter, offset, drops, flicker)")
    sim.add_argument("--headset-light", nargs="+", default=[], metavar="CAMERA",
                     help="synthetic: these headset cameras (mouth, eye_left, eye_right) see the face lit by the "
                          "headset's LEDs instead of the rig's lights (docs/simulator.md)")
    sim.add_argument("--neutral-hold", type=float, default=0.0, metavar="SECONDS",
                     help="the session opens with the face held at rest (relaxed, looking straight ahead) this "
                          "long: the reference a model with a session reference takes (docs/model-package.md)")
    sim.add_argument("--rig", type=int, nargs="?", const=8, default=0, metavar="N",
                     help="also record N capture-rig cameras (8 if N is left out, up to 40) around the head")
    sim.add_argument("--rig-size", default="1280x960", help="rig camera resolution WIDTHxHEIGHT")
    sim.add_argument("--calibration-board", action="store_true",
                     help="a calibration session: a ChArUco board moving through the face region, seen by the "
                          "headset and the rig at once, the head moving in the rig (needs --rig)")
    sim.add_argument("--workers", type=int, default=0, help="render processes (0: one per CPU)")
    sim.add_argument("--quiet", action="store_true", help="no progress bar, and nothing on stderr but errors")
    sim.set_defaults(func=_simulate)

    tr = sub.add_parser("train", help="train the tracking VAE (eq. 9) or the synthetic-only baseline (needs PyTorch)",
                        argument_default=argparse.SUPPRESS)  # an option not given: TrainConfig's default
    tr.add_argument("--real", type=Path, nargs="+", help="real-domain recordings (no z needed)")
    tr.add_argument("--synthetic", type=Path, nargs="+", default=[],
                    help="synthetic recordings with z.csv (required but for --labelled-real)")
    tr.add_argument("--out", type=Path, required=True, help="training folder: checkpoint.pt, metrics.csv")
    tr.add_argument("--steps", type=int, help="optimizer steps (default 1000)")
    tr.add_argument("--batch", type=int, help="headset frames per step (default 16)")
    tr.add_argument("--real-batch", type=int, metavar="N",
                    help="the tracking VAE's real frames in each batch of --batch (default half; the rest synthetic)")
    tr.add_argument("--lr", type=float, help="Adam's learning rate (default 2e-4)")
    tr.add_argument("--lr-schedule", choices=("constant", "cosine"),
                    help="constant (the default) or decayed along half a cosine to 0 at the last step")
    tr.add_argument("--clip-grad-norm", type=float, metavar="X",
                    help="scale each step's gradients down to total L2 norm X where above it (default 0: never)")
    tr.add_argument("--seed", type=int, help="initialization, batches, augmentation and noise: a run is "
                    "reproducible for its seed, data, machine and thread counts (default 0)")
    tr.add_argument("--input-size", type=int, help="encoder input side in pixels (default 64)")
    tr.add_argument("--eye-input-size", type=int, metavar="N",
                    help="the eye cameras' input side in pixels (default: --input-size; models/README.md)")
    tr.add_argument("--base-width", type=int, help="channels of the encoder's first convolution (default 16; the "
                    "paper's 64)")
    tr.add_argument("--kernel-size", type=int, help="the encoder's convolution kernel (default 3; the paper's 4 "
                    "needs 256-pixel inputs)")
    tr.add_argument("--decoder-width", type=int, help="channels of the decoder's first transposed convolution "
                    "(default 64; the paper's 512)")
    tr.add_argument("--decoder-start", type=int, metavar="S",
                    help="the decoder's fully connected layer gives an S×S map (the paper's 1: 1×1; models/README.md)")
    tr.add_argument("--decoder-pool", type=int, metavar="F",
                    help="the decoder reconstructs its target averaged over F×F pixel blocks (1: off; "
                         "models/README.md)")
    tr.add_argument("--device", choices=("cpu", "cuda"), help="where to train (default cpu)")
    tr.add_argument("--checkpoint-every", type=int, metavar="N",
                    help="write checkpoint.pt every N steps and at the end (default 200)")
    tr.add_argument("--lambda-a", type=float,
                    help="weight of eq. 9's A term (the paper's 0.1; models/README.md: why the default uses more)")
    tr.add_argument("--lambda-y", type=float, help="weight of eq. 9's KL term (the paper's 0.1)")
    tr.add_argument("--highpass-sigma", type=float,
                    help="encoder inputs as log intensity minus its Gaussian blur of this many pixels (0: off; "
                         "models/README.md)")
    tr.add_argument("--contrast-sigma", type=float,
                    help="then divide the high-passed input by its local RMS over a Gaussian of this many pixels "
                         "(0: off; needs --highpass-sigma; models/README.md)")
    tr.add_argument("--decoder-target", choices=("input", "highpass", "clean", "intensity"),
                    help="what the decoder reconstructs: the encoder's input (the default); with "
                         "--contrast-sigma, the log high-pass before the local contrast normalization; with "
                         "--augment-light/--augment-noise, the input without that photometric augmentation; or "
                         "the frames' intensities before the input transform (models/README.md)")
    tr.add_argument("--decoder-blur", type=float, metavar="SIGMA",
                    help="the decoder reconstructs its target blurred by a Gaussian of SIGMA pixels (0: off; "
                         "models/README.md)")
    tr.add_argument("--augment-gain", type=float, metavar="G",
                    help="augmentation: each image's intensity gain drawn from [1 - G, 1 + G] (with the high-pass: "
                         "its log-contrast)")
    tr.add_argument("--augment-blur", type=float, metavar="SIGMA",
                    help="augmentation: blur each image by a Gaussian of sigma drawn from [0, SIGMA] input pixels "
                         "(0: off; models/README.md)")
    tr.add_argument("--augment-noise", type=float, metavar="K",
                    help="augmentation: add the headset sensor's noise times k drawn from [0, K] to each image "
                         "(0: off; 1: up to the noise a real frame has; models/README.md)")
    tr.add_argument("--augment-light", type=float, metavar="A",
                    help="augmentation: multiply each image's intensities by exp of a random quadratic field over "
                         "it, coefficients in [-A, A] (0: off; models/README.md)")
    tr.add_argument("--log-floor", type=float, help="the log high-pass takes log(I + this), I in [0, 1] "
                                                     "(default 0.02; larger: dark pixels' noise amplified less)")
    tr.add_argument("--augment-shift", type=float, metavar="F",
                    help="augmentation: translate each image by up to F of its side in x and y")
    tr.add_argument("--augment-scale", type=float, metavar="S",
                    help="augmentation: scale each image by a factor drawn from [1 - S, 1 + S]")
    tr.add_argument("--augment-rotation", type=float, metavar="DEG",
                    help="augmentation: rotate each image by up to DEG degrees")
    tr.add_argument("--session-normalization", action="store_true",
                    help="standardize each image with its session's statistics (a recording's in training, the "
                         "frames so far at run time) instead of its modality's (models/README.md)")
    tr.add_argument("--session-reference", nargs="+", metavar="CAMERA", choices=("mouth", "eye_left", "eye_right"),
                    help="centre these cameras' images on their session's neutral hold (the face at rest, looking "
                         "straight ahead) instead of its mean (needs --session-normalization and recordings with a "
                         "hold: hmdtrack simulate --neutral-hold; models/README.md, session 22)")
    tr.add_argument("--session-median", nargs="+", metavar="CAMERA", choices=("mouth", "eye_left", "eye_right"),
                    help="experimental: centre these cameras' training images on their session's per-pixel median "
                         "instead of its mean (needs --session-normalization; `hmdtrack export` refuses such a "
                         "checkpoint: the runtime keeps no running median; models/README.md, session 27)")
    tr.add_argument("--augment-input-noise", type=float, metavar="K",
                    help="augmentation: add white noise of standard deviation drawn from [0, K] to each "
                         "session-standardized input (needs --session-normalization); the decoder reconstructs the "
                         "input without it (0: off; models/README.md)")
    tr.add_argument("--augment-input-noise-min", type=float, metavar="K0",
                    help="draw that noise's standard deviation from [K0, K] instead (K0 = K: every input as noisy; "
                         "models/README.md)")
    tr.add_argument("--baseline", action="store_true", help="synthetic frames only, no decoder: z from A mu_y")
    tr.add_argument("--labelled-real", action="store_true",
                    help="diagnosis only: train the --baseline on the --real recordings with their own z.csv, "
                         "which §5.1 never has (what the encoder reads of real frames without the transfer)")
    tr.add_argument("--resume", action="store_true", default=False, help="continue from --out/checkpoint.pt")
    tr.add_argument("--threads", type=int,
                    help="threads of torch and of its BLAS library each (0: the CPUs, shared among ranks)")
    tr.add_argument("--quiet", action="store_true", default=False,
                    help="no progress bar, and nothing on stderr but errors")
    tr.set_defaults(func=_train)

    ev = sub.add_parser("eval", help="z of model packages against ground truth, through the C++ runtime")
    ev.add_argument("--model", type=Path, nargs="+", action="extend", required=True, metavar="MODEL",
                    help="model packages: --model A B or --model A --model B")
    ev.add_argument("--recording", type=Path, nargs="+", required=True,
                    help="recordings with groundtruth/z.csv; with several, each model's scores are also averaged "
                         "over them")
    ev.add_argument("--int8", action="store_true", help="also score the int8 encoder of packages that have one")
    ev.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ev.set_defaults(func=_eval)

    rec = sub.add_parser("record", help="record live cameras (or a replay) into a recording: fixtures for "
                                        "hardware-in-the-loop tests")
    rec.add_argument("--out", type=Path, required=True, help="the new recording's folder (docs/recording-format.md)")
    rec.add_argument("--recording", type=Path, help="record a recording's replay (deterministic: frame for frame)")
    rec.add_argument("--realtime", action="store_true", help="--recording: paced like live cameras (may drop)")
    rec.add_argument("--v4l2", nargs="+", metavar="ROLE=DEVICE", help="V4L2 cameras, e.g. mouth=/dev/video0 ...")
    rec.add_argument("--v4l2-size", default="400x400", help="V4L2 capture size WIDTHxHEIGHT")
    rec.add_argument("--v4l2-format", default="gray8", choices=("gray8", "gray16", "yuyv"),
                     help="V4L2 pixel format (YUYV: its Y plane is recorded)")
    rec.add_argument("--v4l2-fps", type=float, default=90.0)
    rec.add_argument("--oak", nargs="+", metavar="ROLE=SOCKET",
                     help="an OAK's cameras (depthai), e.g. mouth=CAM_A eye_left=CAM_B eye_right=CAM_C")
    rec.add_argument("--oak-size", default="400x400", help="OAK capture size WIDTHxHEIGHT (GRAY8)")
    rec.add_argument("--oak-fps", type=float, default=90.0)
    rec.add_argument("--seconds", type=float, help="stop after this long (default: at a replay's end, or Ctrl-C)")
    rec.add_argument("--neutral-hold", type=float, metavar="SECONDS",
                     help="the session opens with the wearer's face at rest for SECONDS from the first frame: the "
                          "recording's neutral hold (default 1 for live cameras; a replay keeps its recording's)")
    rec.add_argument("--calibration", type=Path,
                     help="headset calibration file: each camera's intrinsics and pose into sensor.yaml")
    rec.add_argument("--headset-id", default="", help="written to hmdtrack.yaml")
    rec.add_argument("--json", action="store_true", help="one JSON object on stdout: what was written and dropped")
    rec.add_argument("--quiet", action="store_true", help="no progress line")
    rec.set_defaults(func=_record)

    dv = sub.add_parser("devices", help="the V4L2 cameras on this machine and what they offer, and the OAK devices "
                                        "depthai finds")
    dv.add_argument("--json", action="store_true", help="one JSON object on stdout")
    dv.set_defaults(func=_devices)

    be = sub.add_parser("bench", help="rate, latency, overhead vs bare ONNX Runtime and a Python peer; paper-size "
                                      "encoder (docs/performance.md)")
    be.add_argument("--model", type=Path, default=Path("models/default"), help="the package to measure")
    be.add_argument("--recording", type=Path, default=Path("tests/fixtures/sim-real"), help="the recording replayed")
    be.add_argument("--threads", type=int, default=0,
                    help="ONNX Runtime intra-op threads for --model (0: one CPU fewer than there are, at least one)")
    be.add_argument("--paper-threads", type=int, default=0,
                    help="ONNX Runtime intra-op threads for the paper-size encoder (0: one per CPU)")
    be.add_argument("--inference-cpu", type=_cpu_arg, default=None, metavar="auto|none|N", help=_CPU_HELP)
    be.add_argument("--seconds", type=float, default=4.0, help="measuring time per figure")
    be.add_argument("--speed", type=float, default=1.0, help="real-time replay speed factor")
    be.add_argument("--no-paper-size", action="store_true", help="skip the paper-size encoder (needs PyTorch)")
    be.add_argument("--json", action="store_true", help="one JSON object on stdout (default: a line per figure)")
    be.set_defaults(func=_bench)

    tl = sub.add_parser("translate", help="decode headset frames as the other modality (paper Fig. 11)")
    tl.add_argument("--model", type=Path, required=True, help="a training checkpoint (checkpoint.pt)")
    tl.add_argument("--recording", type=Path, required=True, help="frames of one modality")
    tl.add_argument("--out", type=Path, required=True, help="the grid image (.png)")
    tl.add_argument("--frames", type=int, default=6, help="frames in the grid, spread over the recording")
    tl.set_defaults(func=_translate)

    export = sub.add_parser("export", help="write a model package from an encoder (needs PyTorch)")
    export.add_argument("checkpoint", nargs="?", type=Path,
                        help="a training checkpoint (hmdtrack train's OUT/checkpoint.pt); omit with --init-seed")
    export.add_argument("--out", type=Path, required=True, help="package folder to create")
    export.add_argument("--init-seed", type=int,
                        help="export a freshly initialized, untrained encoder with this seed")
    export.add_argument("--input-size", type=int, default=64, help="encoder input side in pixels (untrained)")
    export.add_argument("--base-width", type=int, default=16, help="channels of the first conv layer (untrained)")
    export.add_argument("--kernel-size", type=int, default=3, help="conv kernel size (untrained)")
    export.add_argument("--name", default="default", help="the package's name in its manifest")
    export.add_argument("--int8", action="store_true",
                        help="also write a statically quantized encoder (QDQ, 7-bit int8 weights per channel)")
    export.add_argument("--calibration-recording", type=Path,
                        help="real-domain recording whose frames calibrate the int8 activation ranges")
    export.add_argument("--quiet", action="store_true", help="nothing on stderr but errors")
    export.set_defaults(func=_export)

    try:
        from hmdtrack_calibration.cli import add_parser as add_calibrate
    except ImportError as e:  # scipy, PyYAML: the calibration tool's own dependencies
        cal = sub.add_parser("calibrate", help=f"headset camera calibration (unavailable: {e})")
        cal.set_defaults(func=lambda _args, e=e: _unavailable("calibrate", e))
    else:
        add_calibrate(sub)
    return parser


def _unavailable(command: str, e: Exception) -> int:
    print(f"hmdtrack {command} needs {e.name}: pip install 'hmdtrack[calibration]'", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.version:
        print(f"hmdtrack {version()}")
        print(f"ONNX Runtime {onnxruntime_version()}")
        return 0
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except BrokenPipeError:
        # The reader of stdout went away (`hmdtrack run ... | head`): stop quietly, as a pipeline's tool does.
        # Python's docs (signal, "Note on SIGPIPE"): stdout pointed at devnull so that its flush at exit
        # does not raise again; 128 + SIGPIPE, the shell's code for it.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except (Error, ValueError, OSError) as e:  # bad input, a file that is not there or not what it should be
        print(f"hmdtrack {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"hmdtrack {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
