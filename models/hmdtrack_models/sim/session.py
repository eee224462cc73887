# SPDX-License-Identifier: Apache-2.0
"""A simulated capture session written as a recording (docs/recording-format.md, docs/simulator.md)."""

from __future__ import annotations

import multiprocessing
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import hmdtrack
import numpy as np
from hmdtrack import ROLES

from . import SIMULATOR_VERSION
from .avatar import Z_DIM, AvatarCode
from .cameras import apply_slip, draw_slip, headset_cameras
from .expression import NAMES, neutral_state, sample_trajectory
from .identity import draw_identity
from .render import CameraRenderer
from .rig import BoardRenderer, BoardSpec, board_poses, head_poses, rig_cameras

EYE_SIDE = {"mouth": None, "eye_left": 1.0, "eye_right": -1.0}
T0_NS = 1_000_000_000_000  # first frame's time: 1000 s on the session's monotonic clock


@dataclass
class SessionConfig:
    out: Path
    domain: str = "real"
    frames: int = 900
    seed: int = 0
    identity: int = 0
    slip_mm: float = 2.0
    slip_deg: float = 1.0
    drop_rate: float | None = None   # None: 0.2 % for real, 0 for synthetic and --clean
    fps: float = 90.0
    width: int = 400
    height: int = 400
    clean: bool = False
    headset_light: tuple[str, ...] = ()  # synthetic: these headset cameras lit by the headset's LEDs
    neutral_hold_s: float = 0.0       # the session opens with the face held at rest this long (its reference)
    workers: int = 0                  # 0: one per CPU
    progress: bool = True
    rig: int = 0                      # capture-rig cameras recorded beside the headset
    calibration_board: bool = False   # a calibration session: a ChArUco board instead of the face
    rig_width: int = 1280
    rig_height: int = 960
    board: BoardSpec = field(default_factory=BoardSpec)

    # Capture artifacts of the real domain (off with clean).
    jitter_ns: float = 150_000.0      # per-frame timestamp noise, standard deviation
    phase_offset_ns: int = 800_000    # constant offset of the eye_right camera's clock
    exposure_sigma: float = 0.015     # per-frame gain variation
    flicker_rate: float = 0.005       # chance per frame and camera of an exposure flicker
    flicker_range: tuple[float, float] = (0.75, 1.25)

    def validate(self) -> None:
        if self.domain not in ("real", "synthetic"):
            raise ValueError(f"--domain must be real or synthetic, got {self.domain!r}")
        if self.frames < 1:
            raise ValueError("--frames must be at least 1")
        if not (1 <= self.fps <= 1000):
            raise ValueError("--fps must be within 1..1000")
        if not (16 <= self.width <= 2048 and 16 <= self.height <= 2048):
            raise ValueError("--size must be within 16x16..2048x2048")
        if self.drop_rate is not None and not (0 <= self.drop_rate < 1):
            raise ValueError("--drop-rate must be within [0, 1)")
        if self.slip_mm < 0 or self.slip_deg < 0:
            raise ValueError("--slip-mm and --slip-deg must not be negative")
        if not 0 <= self.rig <= 40:
            raise ValueError(f"--rig must be within 1..40 cameras, got {self.rig}")
        if self.rig and not (16 <= self.rig_width <= 4096 and 16 <= self.rig_height <= 4096):
            raise ValueError(f"--rig-size must be within 16x16..4096x4096, got {self.rig_width}x{self.rig_height}")
        if self.identity < 0:
            raise ValueError(f"--identity must be 0 or more, got {self.identity}")
        if self.workers < 0:
            raise ValueError(f"--workers must be 0 (one per CPU) or more, got {self.workers}")
        if Path(self.out).exists() and not Path(self.out).is_dir():
            raise ValueError(f"--out {self.out}: is a file, not a folder for the recording")
        if self.calibration_board and self.rig < 1:
            raise ValueError("--calibration-board needs capture-rig cameras (--rig N)")
        unknown = sorted(set(self.headset_light) - set(ROLES))
        if unknown:
            raise ValueError(f"--headset-light: unknown cameras {unknown}, expected some of {list(ROLES)}")
        if self.headset_light and self.domain != "synthetic":
            raise ValueError("--headset-light is for the synthetic domain (the real one is lit by the headset)")
        if not 0 <= self.neutral_hold_s < self.frames / self.fps:
            raise ValueError(f"--neutral-hold must be within [0, {self.frames / self.fps:g}) s, the session's length; "
                             f"got {self.neutral_hold_s:g}")
        if self.neutral_hold_s and self.calibration_board:
            raise ValueError("--neutral-hold is for face sessions, not --calibration-board ones")

    @property
    def neutral_frames(self) -> int:
        """How many of the session's first frames hold the face at rest: those whose instant, i / fps, is
        within the hold."""
        return int(np.ceil(self.neutral_hold_s * self.fps - 1e-9))

    @property
    def artifacts(self) -> bool:
        return self.domain == "real" and not self.clean

    @property
    def effective_drop_rate(self) -> float:
        if not self.artifacts:
            return 0.0 if self.drop_rate is None else self.drop_rate
        return 0.002 if self.drop_rate is None else self.drop_rate


def _keep_large_allocations() -> None:
    """Rendering makes many short-lived arrays of a few hundred KB; glibc returns each to the kernel
    (mmap/munmap) and takes a page fault per page on the next. Raising the mmap and trim thresholds
    keeps them in the heap: measured 19 -> 24 frames/s for 400x400 (docs/performance.md)."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
        libc.mallopt(M_MMAP_THRESHOLD, 32 << 20)
        libc.mallopt(M_TRIM_THRESHOLD, 64 << 20)
    except (OSError, AttributeError):  # not glibc: only slower
        pass


# Each worker process builds its renderers once (rays, sphere hits, textures) and keeps them.
_worker: dict = {}


def _init_worker(config: SessionConfig, cameras: dict, rig: dict, T_rig_head: np.ndarray) -> None:
    """Renderers for every camera, in recording order: the headset's, then the rig's."""
    _keep_large_allocations()
    idt = draw_identity(config.identity)
    renderers = []
    if config.calibration_board:
        renderers += [BoardRenderer(cameras[r], config.board, ir=True) for r in ROLES]
        renderers += [BoardRenderer(c, config.board, ir=False) for c in rig.values()]
    else:
        renderers += headset_renderers(config, cameras, idt)
        # The rig sees the face in visible light from where the (still) head puts it: its cameras
        # in the head frame are T_head_rig · T_rig_cam.
        T_head_rig = np.linalg.inv(T_rig_head[0])
        for cam in rig.values():
            in_head = type(cam)(cam.name, cam.width, cam.height, cam.K, cam.dist, T_head_rig @ cam.T_head_cam)
            renderers.append(CameraRenderer(in_head, idt, "synthetic", (1.0, -1.0)))
    _worker["renderers"] = renderers
    _worker["config"] = config


def _render_frame(job):
    """Frame i of every camera: uint8 images, in recording order. Its noise comes from a generator of its
    own (seed, frame, camera), so the result does not depend on which process rendered it."""
    i, s, exposures, boards = job
    config = _worker["config"]
    out = []
    for c, renderer in enumerate(_worker["renderers"]):
        rng = np.random.default_rng([config.seed, 7, i, c])
        if config.calibration_board:
            image = renderer.render(boards[0] if c < len(ROLES) else boards[1], rng)
        else:
            image, _ = renderer.render(s, rng, exposures[c] if c < len(ROLES) else 1.0)
        image += 0.5
        np.clip(image, 0, 255, out=image)
        out.append(image.astype(np.uint8))
    return i, out


def session_states(config: SessionConfig) -> np.ndarray:
    """The session's expression state per frame [frames, 15]: its own stream of the seed, the face at rest
    over the neutral hold (the trajectory after it as without one)."""
    states = sample_trajectory(config.frames, config.fps, np.random.default_rng([config.seed, 1]))
    states[:config.neutral_frames] = neutral_state()
    return states


def session_slip(config: SessionConfig) -> np.ndarray:
    """The session's headset slip T_head_headset: its own stream of the seed."""
    return draw_slip(np.random.default_rng([config.seed, 2]), config.slip_mm, config.slip_deg)


def headset_renderers(config: SessionConfig, cameras: dict, idt) -> list[CameraRenderer]:
    """The headset cameras' face renderers, in recording order."""
    return [CameraRenderer(cameras[r], idt, config.domain, EYE_SIDE[r],
                           headset_light=True if r in config.headset_light else None) for r in ROLES]


def simulate(config: SessionConfig) -> Path:
    """Writes one session; returns its folder. The same config gives bit-identical files."""
    config.validate()
    _keep_large_allocations()
    idt = draw_identity(config.identity)
    n, fps = config.frames, config.fps
    states = session_states(config)
    z = AvatarCode()(states)
    T_slip = session_slip(config)
    nominal = headset_cameras(config.width, config.height, idt.ipd)
    cameras = apply_slip(nominal, T_slip)
    rig = rig_cameras(config.rig, config.rig_width, config.rig_height) if config.rig else {}
    T_rig_head = head_poses(np.random.default_rng([config.seed, 4]), n, fps, moving=config.calibration_board)
    if config.calibration_board:
        T_head_board = board_poses(np.random.default_rng([config.seed, 5]), n, fps, config.board, cameras)
        T_rig_board = T_rig_head @ T_head_board

    rng = np.random.default_rng([config.seed, 3])
    period = 1e9 / fps
    instants = T0_NS + np.rint(np.arange(n) * period).astype(np.int64)
    stamps, keep, exposure = {}, {}, np.ones((n, len(ROLES)))
    for c, role in enumerate(ROLES):
        t = instants.copy()
        if config.artifacts:
            jitter = np.clip(rng.normal(0, config.jitter_ns, n), -3 * config.jitter_ns, 3 * config.jitter_ns)
            t = t + np.rint(jitter).astype(np.int64) + (config.phase_offset_ns if role == "eye_right" else 0)
            exposure[:, c] = 1 + rng.normal(0, config.exposure_sigma, n)
            flicker = rng.random(n) < config.flicker_rate
            exposure[flicker, c] *= rng.uniform(*config.flicker_range, int(flicker.sum()))
        stamps[role] = t
        keep[role] = rng.random(n) >= config.effective_drop_rate

    info = hmdtrack.RecordingInfo()
    info.domain = config.domain
    info.headset_id = f"sim-{config.identity}"
    slip_mm = float(np.linalg.norm(T_slip[:3, 3]) * 1e3)
    slip_deg = float(np.rad2deg(np.arccos(np.clip((np.trace(T_slip[:3, :3]) - 1) / 2, -1, 1))))
    metadata = {
        "simulator": "hmdtrack simulate", "simulator_version": SIMULATOR_VERSION, "domain": config.domain,
        "seed": str(config.seed), "identity": str(config.identity), "frames": str(n), "fps": f"{fps:g}",
        "clean": str(config.clean).lower(), "drop_rate": f"{config.effective_drop_rate:g}",
        "slip_translation_mm": f"{slip_mm:.6f}", "slip_rotation_deg": f"{slip_deg:.6f}",
        **idt.as_metadata(),
    }
    if config.headset_light:
        metadata["headset_light"] = ",".join(r for r in ROLES if r in config.headset_light)
    if config.neutral_frames:
        # Frames stamped before this instant hold the face at rest: half a period after the hold's last
        # frame, clear of the timestamps' jitter (150 µs; docs/recording-format.md, "neutral_hold_end_ns").
        metadata["neutral_hold_end_ns"] = str(int(instants[config.neutral_frames - 1] + round(period / 2)))
    if config.rig:
        metadata["rig_cameras"] = str(config.rig)
        metadata["session"] = "calibration" if config.calibration_board else "face"
    if config.calibration_board:
        metadata.update(config.board.as_metadata())
    info.metadata = metadata  # (a property that converts: assign the whole map)
    workers = config.workers or os.cpu_count() or 1
    with hmdtrack.RecordingWriter(str(config.out), info) as writer:
        for role in ROLES:
            cam = hmdtrack.CameraInfo()
            cam.role = role
            cam.width, cam.height, cam.rate_hz = config.width, config.height, fps
            cam.intrinsics = nominal[role].intrinsics
            cam.distortion = [float(v) for v in nominal[role].dist]
            # T_BS: where the headset's design puts the camera (body = head, nominal fit). The truth,
            # slip included, is in groundtruth/T_head_cam.yaml.
            cam.T_BS = [float(v) for v in nominal[role].T_head_cam.ravel()]
            writer.add_camera(cam)
        for rc in rig.values():
            cam = hmdtrack.CameraInfo()
            cam.role = "rig"
            cam.width, cam.height, cam.rate_hz = rc.width, rc.height, fps
            cam.intrinsics = rc.intrinsics
            cam.distortion = [float(v) for v in rc.dist]
            cam.T_BS = [float(v) for v in rc.T_head_cam.ravel()]  # body = the rig: T_rig_cam
            writer.add_camera(cam)
        boards = (lambda i: (T_head_board[i], T_rig_board[i])) if config.calibration_board else (lambda i: None)
        jobs = ((i, states[i], exposure[i], boards(i)) for i in range(n))
        bar = _progress(n, config)
        if workers > 1:
            ctx = multiprocessing.get_context("fork")
            with ctx.Pool(workers, initializer=_init_worker, initargs=(config, cameras, rig, T_rig_head)) as pool:
                for i, images in pool.imap(_render_frame, jobs, chunksize=4):
                    _write(writer, i, images, stamps, keep, instants)
                    bar.update(1)
        else:
            _init_worker(config, cameras, rig, T_rig_head)
            for job in jobs:
                i, images = _render_frame(job)
                _write(writer, i, images, stamps, keep, instants)
                bar.update(1)
        bar.close()
        if not config.calibration_board:
            writer.write_groundtruth("z", [f"z{k}" for k in range(Z_DIM)], instants, z)
            writer.write_groundtruth("expression", list(NAMES), instants, states)
        writer.write_transforms("T_head_cam", {r: [float(v) for v in cameras[r].T_head_cam.ravel()] for r in ROLES})
        if config.rig:
            # rig.yaml: T_rig_cam of every rig camera, by its folder name (intrinsics are in sensor.yaml).
            names = [f"cam{len(ROLES) + k}" for k in range(len(rig))]
            T_rig_cam = {nm: [float(v) for v in c.T_head_cam.ravel()] for nm, c in zip(names, rig.values())}
            writer.write_transforms("rig", T_rig_cam)
            writer.write_groundtruth("head_pose", _matrix_columns("T_rig_head"), instants, T_rig_head.reshape(n, 16))
            if not config.calibration_board:
                _write_meshes(Path(config.out) / "groundtruth" / "mesh", idt, states, instants, T_rig_head)
        if config.calibration_board:
            writer.write_groundtruth("board_pose", _matrix_columns("T_rig_board"), instants, T_rig_board.reshape(n, 16))
    return config.out


# The tracked mesh of a face session: what a multi-view stereo reconstruction from the rig gives,
# here the face as seen by a virtual frontal scanner (1 mm grid over 9 × 15 cm), triangulated.
SCANNER_DISTANCE = 0.6
SCANNER_ELEVATION_DEG = 30.0
SCANNER_PX_PER_M = 1000.0
SCANNER_SIZE = (90, 150)
MESH_MAX_STEP = 0.003  # m: no triangle across a depth step larger than this (an occluding edge)


def _write_meshes(folder: Path, idt, states: np.ndarray, instants: np.ndarray, T_rig_head: np.ndarray) -> None:
    """groundtruth/mesh/<timestamp>.ply: the face surface at each instant, in the rig frame (metres)."""
    from hmdtrack.mesh import Mesh, write_ply

    from .cameras import Camera, look_at

    w, h = SCANNER_SIZE
    f = SCANNER_PX_PER_M * SCANNER_DISTANCE
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
    target = np.array([0.0, -0.035, 0.0])
    # From below the face's front (the rig's lower cameras), where the headset cameras look from too.
    direction = np.array([0.0, -np.sin(np.radians(SCANNER_ELEVATION_DEG)), np.cos(np.radians(SCANNER_ELEVATION_DEG))])
    scanner = Camera("scanner", w, h, K, np.zeros(4), look_at(target + SCANNER_DISTANCE * direction, target))
    renderer = CameraRenderer(scanner, idt, "synthetic", (1.0, -1.0))
    index = np.arange(w * h).reshape(h, w)
    quads = np.stack([index[:-1, :-1], index[:-1, 1:], index[1:, 1:], index[1:, :-1]], -1).reshape(-1, 4)
    folder.mkdir(parents=True, exist_ok=True)
    for i, s in enumerate(states):
        points, hit = renderer.surface(s)
        p, ok = points.reshape(-1, 3), hit.ravel()
        depth = p[:, 2]
        good = ok[quads].all(1) & (np.ptp(depth[quads], axis=1) < MESH_MAX_STEP)
        q = quads[good]
        faces = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
        used = np.unique(faces)
        remap = np.full(len(p), -1)
        remap[used] = np.arange(len(used))
        p_rig = p[used] @ T_rig_head[i][:3, :3].T + T_rig_head[i][:3, 3]
        write_ply(folder / f"{instants[i]}.ply", Mesh(p_rig, remap[faces]))


def _matrix_columns(name: str) -> list[str]:
    """Column names of a 4x4 row-major matrix: NAME_00 .. NAME_33."""
    return [f"{name}_{r}{c}" for r in range(4) for c in range(4)]


def _write(writer, i, images, stamps, keep, instants):
    for c, image in enumerate(images):
        if c >= len(ROLES):  # rig cameras: genlocked to the session clock, none dropped
            writer.write_frame(c, int(instants[i]), image)
        elif keep[ROLES[c]][i]:
            writer.write_frame(c, int(stamps[ROLES[c]][i]), image)


def _progress(total, config):
    from tqdm import tqdm

    return tqdm(total=total, desc=f"simulate {config.domain}", unit="frame", file=sys.stderr,
                disable=not config.progress)
