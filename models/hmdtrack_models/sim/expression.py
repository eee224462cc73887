# SPDX-License-Identifier: Apache-2.0
"""Expression state s_t and its trajectories.

Every call draws from the same generative process, so two recordings with different seeds are
unpaired but share a distribution, which is all §5.1 asks of real and synthetic sequences.
"""

from __future__ import annotations

import numpy as np

# name: (low, high). Gaze angles are in [-1, 1] (scaled to radians by the eye model); the rest in [0, 1].
PARAMETERS: dict[str, tuple[float, float]] = {
    "jaw_open": (0.0, 1.0),
    "lip_stretch": (0.0, 1.0),
    "pucker": (0.0, 1.0),
    "funnel": (0.0, 1.0),
    "smile_left": (0.0, 1.0),
    "smile_right": (0.0, 1.0),
    "cheek_puff": (0.0, 1.0),
    "tongue_out": (0.0, 1.0),
    "gaze_yaw": (-1.0, 1.0),
    "gaze_pitch": (-1.0, 1.0),
    "vergence": (0.0, 1.0),
    "blink_left": (0.0, 1.0),
    "blink_right": (0.0, 1.0),
    "squint": (0.0, 1.0),
    "brow_raise": (0.0, 1.0),
}
NAMES = tuple(PARAMETERS)
INDEX = {name: i for i, name in enumerate(NAMES)}


def neutral_state() -> np.ndarray:
    """The face at rest, as a wearer holds it when a session's reference is taken (a calibration prompt:
    relax, look straight ahead): every parameter 0 but lip stretch at 0.3, where the trajectories hold it
    between talk spurts, and vergence at 0.3, their mean (`_simulate`)."""
    s = np.zeros(len(NAMES))
    s[INDEX["lip_stretch"]] = 0.3
    s[INDEX["vergence"]] = 0.3
    return s


def smooth_noise(rng: np.random.Generator, frames: int, fps: float, timescale_s: float) -> np.ndarray:
    """Zero-mean, unit-variance noise low-passed by a Gaussian of `timescale_s`. Scaled by the filter's
    own gain, not by the sample's spread, so a short sequence is a piece of the same process."""
    sigma = max(timescale_s * fps, 0.5)
    pad = int(4 * sigma) + 1
    white = rng.standard_normal(frames + 2 * pad)
    k = np.exp(-0.5 * (np.arange(-pad, pad + 1) / sigma) ** 2)
    k /= np.sqrt(np.sum(k * k))
    return np.convolve(white, k, mode="same")[pad:pad + frames]


def _sparse_activation(rng, frames, fps, timescale_s, threshold):
    """Mostly 0, now and then a smooth excursion towards 1 (an expression coming and going)."""
    x = smooth_noise(rng, frames, fps, timescale_s)
    return np.clip((x - threshold) / 1.2, 0.0, 1.0)


def _speech(rng, frames, fps):
    """Jaw motion of speech: talk spurts of 1–4 s with 3–7 Hz syllabic motion, pauses in between."""
    t = 0.0
    talking = np.zeros(frames)
    on = rng.random() < 0.6
    duration = frames / fps
    while t < duration:
        length = rng.uniform(1.0, 4.0) if on else rng.uniform(0.3, 2.0)
        a, b = int(t * fps), int(min(duration, t + length) * fps)
        talking[a:b] = 1.0 if on else 0.0
        t += length
        on = not on
    ramp = _gaussian_smooth(talking, 0.08 * fps)
    bp = _bandpass(rng, frames, fps, 3.0, 7.0)
    syllables = np.sqrt(bp * bp + 0.1) - np.sqrt(0.1)  # a smooth |bp|: no kinks at the zero crossings
    # Jaw speed in speech stays below ~150 mm/s: smoothing over ~20 ms removes the clip's corners.
    return ramp, _gaussian_smooth(np.clip(0.05 + 0.4 * ramp * syllables, 0.0, 1.0), 0.02 * fps)


def _gaussian_smooth(x, sigma):
    if sigma < 0.5:
        return x
    pad = int(4 * sigma) + 1
    k = np.exp(-0.5 * (np.arange(-pad, pad + 1) / sigma) ** 2)
    return np.convolve(np.pad(x, pad, mode="edge"), k / k.sum(), mode="same")[pad:pad + len(x)]


def _bandpass(rng, frames, fps, low_hz, high_hz):
    white = rng.standard_normal(frames)
    spectrum = np.fft.rfft(white)
    f = np.fft.rfftfreq(frames, 1.0 / fps)
    spectrum[(f < low_hz) | (f > high_hz)] = 0.0
    x = np.fft.irfft(spectrum, frames)
    return x / (x.std() + 1e-9) if frames > 1 else x


def _blinks(rng, frames, fps):
    """Blink events (Poisson, ~17/min), 120–200 ms, a quick close and slower opening; ~5% are winks."""
    left, right = np.zeros(frames), np.zeros(frames)
    t = rng.exponential(3.5)
    duration = frames / fps
    while t < duration:
        length = rng.uniform(0.12, 0.2)
        i = np.arange(int(t * fps), min(frames, int((t + length) * fps) + 1))
        phase = (i / fps - t) / length
        close = 0.35
        profile = np.where(phase < close, np.sin(0.5 * np.pi * phase / close),
                           np.cos(0.5 * np.pi * (phase - close) / (1 - close)))
        profile = np.clip(profile, 0, 1)
        which = rng.random()
        if which > 0.025:
            left[i] = np.maximum(left[i], profile)
        if which < 0.025 or which > 0.05:
            right[i] = np.maximum(right[i], profile)
        t += length + rng.exponential(3.5)
    return left, right


def _saccades(rng, frames, fps):
    """Fixations (mean 0.4 s) joined by saccades of 30–60 ms, plus slow drift."""
    yaw, pitch = np.zeros(frames), np.zeros(frames)
    t, cur = 0.0, np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.4, 0.4)])
    duration = frames / fps
    while t < duration:
        nxt = np.array([rng.uniform(-0.8, 0.8), rng.uniform(-0.6, 0.6)])
        move = rng.uniform(0.03, 0.06)
        fix = rng.exponential(0.4) + 0.1
        for a, b, kind in ((t, t + move, "saccade"), (t + move, t + move + fix, "fixation")):
            i = np.arange(int(a * fps), min(frames, int(b * fps)))
            if kind == "saccade":
                w = 0.5 - 0.5 * np.cos(np.pi * np.clip((i / fps - a) / move, 0, 1))
                val = cur[None] + w[:, None] * (nxt - cur)[None]
            else:
                val = np.repeat(nxt[None], len(i), axis=0)
            yaw[i], pitch[i] = val[:, 0], val[:, 1]
        cur = nxt
        t += move + fix
    drift = 0.02
    return (np.clip(yaw + drift * smooth_noise(rng, frames, fps, 0.5), -1, 1),
            np.clip(pitch + drift * smooth_noise(rng, frames, fps, 0.5), -1, 1))


# The process is simulated at this rate or finer and sampled at the recording's: its fastest parts
# (syllables at 3-7 Hz, blinks of 120-200 ms, saccades of 30-60 ms) would otherwise be aliased away
# at a low frame rate — at 2 Hz the jaw's syllabic band lies above Nyquist and the jaw never moved.
PROCESS_RATE_HZ = 90.0


def sample_trajectory(frames: int, fps: float, rng: np.random.Generator) -> np.ndarray:
    """s_t for t = 0..frames-1 at `fps`: float64 [frames, len(NAMES)], each column within its range.
    Below PROCESS_RATE_HZ the trajectory is simulated at a whole multiple of `fps` and subsampled, so
    a recording at any rate samples the same continuous-time process (at or above it, bit-identical
    to simulating at `fps`)."""
    step = max(1, int(np.ceil(PROCESS_RATE_HZ / fps - 1e-9)))
    if step == 1 or frames == 0:
        return _simulate(frames, fps, rng)
    return _simulate((frames - 1) * step + 1, fps * step, rng)[::step].copy()


def _simulate(frames: int, fps: float, rng: np.random.Generator) -> np.ndarray:
    s = np.zeros((frames, len(NAMES)))
    talking, jaw = _speech(rng, frames, fps)
    s[:, INDEX["jaw_open"]] = jaw
    vowel = smooth_noise(rng, frames, fps, 0.15)
    s[:, INDEX["lip_stretch"]] = np.clip(0.3 + 0.3 * talking * vowel, 0, 1)
    pucker = 0.5 * talking * np.maximum(0, -vowel) + _sparse_activation(rng, frames, fps, 1.0, 1.5)
    s[:, INDEX["pucker"]] = np.clip(pucker, 0, 1)
    s[:, INDEX["funnel"]] = np.clip(0.4 * talking * np.maximum(0, smooth_noise(rng, frames, fps, 0.12)), 0, 1)
    smile = _sparse_activation(rng, frames, fps, 1.5, 0.4)
    asym = 0.2 * smooth_noise(rng, frames, fps, 2.0)
    s[:, INDEX["smile_left"]] = np.clip(smile * (1 + asym), 0, 1)
    s[:, INDEX["smile_right"]] = np.clip(smile * (1 - asym), 0, 1)
    s[:, INDEX["cheek_puff"]] = _sparse_activation(rng, frames, fps, 1.0, 1.6) * (1 - talking)
    s[:, INDEX["tongue_out"]] = _sparse_activation(rng, frames, fps, 0.6, 1.9) * (1 - talking)
    yaw, pitch = _saccades(rng, frames, fps)
    s[:, INDEX["gaze_yaw"]], s[:, INDEX["gaze_pitch"]] = yaw, pitch
    s[:, INDEX["vergence"]] = np.clip(0.3 + 0.2 * smooth_noise(rng, frames, fps, 2.0), 0, 1)
    s[:, INDEX["blink_left"]], s[:, INDEX["blink_right"]] = _blinks(rng, frames, fps)
    s[:, INDEX["squint"]] = np.clip(0.5 * smile + _sparse_activation(rng, frames, fps, 1.2, 1.4), 0, 1)
    s[:, INDEX["brow_raise"]] = _sparse_activation(rng, frames, fps, 1.0, 1.0)
    return s
