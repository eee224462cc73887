# SPDX-License-Identifier: Apache-2.0
"""Rendering one headset camera: ray casting into the face, then the light of one modality.

Geometry, per camera and per frame:
- the face skin is a height field z = h(x, y) in the head frame (cheeks, nose, brows, eye sockets,
  lips, the mouth opening with teeth, tongue and the dark cavity, the jaw), evaluated on a grid that
  covers what this camera sees, and intersected per pixel by Newton steps with bilinear look-ups
  (cv2.remap), so the cost per pixel does not depend on how many features the face has;
- each eye is analytic: a lid shell (a sphere just outside the eyeball) with the palpebral fissure
  cut out of it by the two lid curves, the eyeball sphere (sclera) and a cornea sphere bulging in
  front of it, with iris and pupil on the iris plane behind the cornea (no refraction).

Light:
- `real`: the headset's near-field IR LEDs beside each camera (inverse-square falloff, Lambert, LED
  beam pattern), dark pupil, corneal glints (specular reflections of the LEDs), a sub-surface-like
  blur on skin, lens vignetting, shot and read noise, per-frame exposure/gain variation;
- `synthetic`: what the paper renders from the capture rig: visible-light albedo (skin tone,
  red lips, coloured iris) under the rig's distant lights, converted to gray, no glints, the mild blur
  and low noise of image-based rendering, no vignetting.
"""

from __future__ import annotations

from collections import OrderedDict

import cv2
import numpy as np

from .cameras import Camera
from .expression import INDEX
from .identity import Identity, gray

# Materials, also returned as a label image for tests.
SKIN, LIP, BROW, TEETH, TONGUE, CAVITY, LID, LASH, SCLERA, IRIS, PUPIL, BACKGROUND = range(12)
MATERIAL_NAMES = ("skin", "lip", "brow", "teeth", "tongue", "cavity", "lid", "lash", "sclera", "iris", "pupil",
                  "background")

LID_MARGIN = 0.0016      # m, lid shell radius beyond the eyeball
CORNEA_RADIUS = 0.0078   # m (Gullstrand's schematic eye)
CORNEA_OFFSET = 0.0054   # m, cornea centre in front of the eyeball centre along the gaze
IRIS_DEPTH = 0.0102      # m, iris plane in front of the eyeball centre
LID_REGION = np.deg2rad(70.0)  # the lid shell exists within this angle of the eye's forward axis
FISSURE_HALF_WIDTH = 0.78      # rad, lateral half-width of the eye opening on the lid shell
GAZE_YAW, GAZE_PITCH, VERGENCE = 0.55, 0.4, 0.08  # rad per unit of the expression parameters
NEWTON_STEPS = 8


def _smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _gauss(x, y, sx, sy):
    return np.exp(-0.5 * ((x / sx) ** 2 + (y / sy) ** 2))


def face_height(X: np.ndarray, Y: np.ndarray, s: np.ndarray, idt: Identity):
    """Skin surface h(x, y) and material ids on a grid (head frame, metres)."""
    jaw, stretch, pucker, funnel = (s[INDEX[n]] for n in ("jaw_open", "lip_stretch", "pucker", "funnel"))
    tongue, puff, brow_up = s[INDEX["tongue_out"]], s[INDEX["cheek_puff"]], s[INDEX["brow_raise"]]
    # The subject's left is +x.
    smile = np.where(X > 0, s[INDEX["smile_left"]], s[INDEX["smile_right"]])

    # Mouth opening, in mouth-local coordinates (u across, v up from the mouth centre).
    half_w = idt.mouth_width * (1 + 0.25 * stretch - 0.35 * pucker - 0.2 * funnel + 0.2 * smile)
    gap = 0.0004 + 0.012 * jaw + 0.004 * funnel
    jaw_drop = 0.8 * gap
    v = Y - idt.mouth_y
    r = X / half_w
    profile = np.sqrt(np.clip(1 - r * r, 0, 1)) ** (1 - 0.6 * funnel)
    mid = 0.006 * smile * r * r
    upper_edge = mid + 0.2 * gap * profile
    lower_edge = mid - 0.8 * gap * profile

    # The jaw carries everything below the mouth down and a little back.
    below = _smoothstep(0.0, -0.012, v - lower_edge)
    Yb = Y + jaw_drop * below
    h = idt.face_front - X ** 2 / (2 * idt.face_width) - (Yb + 0.03) ** 2 / (2 * idt.face_height) - 0.004 * jaw * below
    mat = np.full(X.shape, SKIN, np.uint8)

    ex = idt.ipd / 2
    R_lid = idt.eye_radius + LID_MARGIN
    for side in (1.0, -1.0):
        h -= idt.socket_depth * _gauss(X - side * ex, Y, 0.02, 0.016)
        # The lids: around the eye opening the skin is carved to just behind the lid shell, so that the
        # shell (rendered by the eye model, opening and all) shows there and the face elsewhere.
        dx = X - side * ex
        rho2 = dx * dx + Y * Y
        z_shell = np.sqrt(np.maximum(R_lid * R_lid - rho2, 0))
        theta = np.arctan2(dx, np.maximum(z_shell, 1e-4))
        phi = np.arcsin(np.clip(Y / R_lid, -1, 1))
        lid_zone = (_smoothstep(FISSURE_HALF_WIDTH + 0.35, FISSURE_HALF_WIDTH + 0.2, np.abs(theta))
                    * _smoothstep(-0.85, -0.7, phi) * _smoothstep(1.05, 0.9, phi) * (rho2 < R_lid * R_lid))
        h = np.where(lid_zone > 0, (1 - lid_zone) * h + lid_zone * np.minimum(h, z_shell - 0.0006), h)
        brow_y = idt.brow_height + 0.005 * brow_up
        h += 0.004 * _gauss(X - side * ex, Y - brow_y, 0.02, 0.006)
        lx = (X - side * ex) / 0.02
        arch = brow_y + 0.003 * (1 - lx ** 2)
        mat[(np.abs(lx) < 1) & (np.abs(Y - arch) < 0.0028 * (1 - 0.5 * lx ** 2))] = BROW
    # Nose: a ridge between the eyes widening towards the tip.
    width = 0.006 + 0.12 * np.clip(-Y, 0, 0.05)
    h += 0.017 * np.exp(-0.5 * (X / width) ** 2) * _smoothstep(0.012, -0.004, Y) * _smoothstep(-0.058, -0.046, Y)
    # Cheeks: puffed, and raised by a smile.
    h += 0.010 * puff * _gauss(np.abs(X) - 0.042, Y - idt.mouth_y - 0.004, 0.016, 0.016)
    h += 0.003 * smile * _gauss(np.abs(X) - 0.035, Y - idt.mouth_y - 0.018, 0.012, 0.012)

    # Lips: ridges above and below the opening, pushed forward by pucker and funnel.
    thick = idt.lip_thickness * (1 + 0.4 * pucker)
    across = np.abs(r) < 1.08
    upper = across & (v >= upper_edge) & (v < upper_edge + thick)
    lower = across & (v <= lower_edge) & (v > lower_edge - 1.1 * thick)
    bulge = (0.003 + 0.007 * pucker + 0.003 * funnel) * np.sqrt(np.clip(1 - (r / 1.08) ** 2, 0, 1))
    h += np.where(upper, bulge * np.sin(np.pi * np.clip((v - upper_edge) / thick, 0, 1)), 0)
    h += np.where(lower, bulge * np.sin(np.pi * np.clip((lower_edge - v) / (1.1 * thick), 0, 1)), 0)
    mat[upper | lower] = LIP

    # Inside the mouth: a dark cavity, upper teeth under the upper lip, lower teeth, the tongue.
    inside = (np.abs(r) < 1) & (v < upper_edge) & (v > lower_edge)
    front = h.copy()
    h = np.where(inside, front - 0.02, h)
    mat[inside] = CAVITY
    teeth_up = inside & (v > upper_edge - 0.009) & (np.abs(r) < 0.78)
    teeth_low = inside & (v < lower_edge + 0.003) & (np.abs(r) < 0.7)
    h = np.where(teeth_up | teeth_low, front - 0.006, h)
    mat[teeth_up | teeth_low] = TEETH
    tongue_c = lower_edge + 0.004 - 0.014 * tongue
    tongue_r = _gauss(X, v - tongue_c, 0.012, 0.006 + 0.006 * tongue)
    tongue_z = front - 0.013 + 0.026 * tongue - 0.006 * (1 - tongue_r)
    show = (tongue_r > 0.35) & (inside | (tongue > 0.25)) & (tongue_z > h)
    h = np.where(show, tongue_z, h)
    mat[show] = TONGUE
    return h.astype(np.float32), mat


class Eye:
    """One eye's state in the head frame for a frame: gaze, lids, pupil."""

    def __init__(self, idt: Identity, side: float, s: np.ndarray):
        self.centre = np.array([side * idt.ipd / 2, 0.0, 0.0])
        self.R = idt.eye_radius
        self.R_lid = idt.eye_radius + LID_MARGIN
        which = "left" if side > 0 else "right"
        # Vergence turns each eye towards the nose (-x for the left eye at +x).
        yaw = GAZE_YAW * s[INDEX["gaze_yaw"]] - side * VERGENCE * s[INDEX["vergence"]]
        pitch = GAZE_PITCH * s[INDEX["gaze_pitch"]]
        self.gaze = np.array([np.sin(yaw) * np.cos(pitch), np.sin(pitch), np.cos(yaw) * np.cos(pitch)])
        blink, squint = s[INDEX[f"blink_{which}"]], s[INDEX["squint"]]
        openness = (1 - blink) * (1 - 0.45 * squint)
        # Lid elevations (rad) at the middle of the fissure; the upper lid follows the gaze up and down.
        closed = -0.12
        self.upper = closed + openness * (0.62 + 0.5 * pitch - closed)
        self.lower = closed + (1 - 0.5 * squint) * (-0.42 + 0.15 * min(pitch, 0.0) - closed) * (1 - 0.6 * blink)
        self.iris_radius = idt.iris_radius
        self.pupil_radius = idt.pupil_radius

    @property
    def pupil_centre(self) -> np.ndarray:
        return self.centre + IRIS_DEPTH * self.gaze


def _sphere(o, dx, dy, dz, c, R):
    """Nearest positive ray parameter of a sphere hit (rays o + t d, d as three arrays), +inf on a miss."""
    oc = o - c
    b = dx * np.float32(oc[0]) + dy * np.float32(oc[1]) + dz * np.float32(oc[2])
    disc = b * b - np.float32(np.dot(oc, oc) - R * R)
    root = np.sqrt(np.maximum(disc, 0))
    t = -b - root
    t = np.where(t > 0, t, -b + root)
    return np.where((disc > 0) & (t > 0), t, np.float32(np.inf)).astype(np.float32)


MARCH_STEPS = 16
BISECTIONS = 6
GEOMETRY_STRIDE = 2  # rays marched per pixel along each axis: 1 in 2
GEOMETRY_CACHE_STEP = 1 / 64  # expression parameters are quantized to this for the geometry cache
GEOMETRY_CACHE_SIZE = 16  # entries (~4 MB each at 400x400): recent frames are what repeats
Z_TOP, Z_BOTTOM = 0.05, -0.04  # the face lies between these planes (head frame)


class CameraRenderer:
    """Renders one camera of one session. What does not change within a session (rays, their hits on
    the eyeball and lid spheres, whose centres are fixed in the head, lens vignetting, skin texture)
    is computed once; a frame costs a height-field march and the shading."""

    def __init__(self, camera: Camera, identity: Identity, domain: str, eye_side: float | tuple | None,
                 grid_cells: int = 320, headset_light: bool | None = None):
        """`eye_side`: the eye this camera sees (+1 the left one at +x, -1 the right), a tuple of both for
        a camera that sees the whole face, or None. `headset_light`: the face lit by the headset's LEDs
        (the real domain's light) rather than the rig's; None: as the domain is lit. A synthetic view lit so
        keeps the synthetic albedo, sensor and exposure: what shading the capture's geometry and albedo
        with a model of the headset's LEDs gives (models/README.md, session 16)."""
        if domain not in ("real", "synthetic"):
            raise ValueError(f"domain must be 'real' or 'synthetic', got {domain!r}")
        self.camera, self.idt, self.domain = camera, identity, domain
        self.headset_light = domain == "real" if headset_light is None else bool(headset_light)
        self.eye_sides = () if eye_side is None else tuple(eye_side) if isinstance(eye_side, tuple) else (eye_side,)
        origin, d = camera.rays()
        self.o = origin
        self.dx, self.dy, self.dz = (np.ascontiguousarray(d[..., k], dtype=np.float32) for k in range(3))
        # Ray parameters where each ray crosses the top and bottom planes of the face's slab.
        dz = np.minimum(self.dz, -1e-3)
        self.t_near = np.maximum((Z_TOP - self.o[2]) / dz, 0).astype(np.float32)
        self.t_far = np.minimum((Z_BOTTOM - self.o[2]) / dz, self.t_near + 0.25).astype(np.float32)
        # Grid over the part of the face this camera sees.
        t0 = -self.o[2] / dz
        hx, hy = self.o[0] + t0 * self.dx, self.o[1] + t0 * self.dy
        bounds = np.array([[-0.09, 0.09], [-0.15, 0.07]])
        lo = np.array([np.percentile(hx, 0.5), np.percentile(hy, 0.5)]) - 0.012
        hi = np.array([np.percentile(hx, 99.5), np.percentile(hy, 99.5)]) + 0.012
        lo, hi = np.clip(lo, bounds[:, 0], bounds[:, 1]), np.clip(hi, bounds[:, 0], bounds[:, 1])
        self.cell = float(max(hi - lo) / grid_cells)
        self.lo = lo
        n = np.ceil((hi - lo) / self.cell).astype(int) + 1
        xs, ys = lo[0] + self.cell * np.arange(n[0]), lo[1] + self.cell * np.arange(n[1])
        self.X, self.Y = (a.astype(np.float32) for a in np.meshgrid(xs, ys))
        # Grid coordinates along each ray: px = ax + t * bx, py = ay + t * by.
        self.ax = np.float32((self.o[0] - lo[0]) / self.cell)
        self.ay = np.float32((self.o[1] - lo[1]) / self.cell)
        self.bx, self.by = (self.dx / self.cell).astype(np.float32), (self.dy / self.cell).astype(np.float32)
        k = GEOMETRY_STRIDE
        size = (camera.width // k, camera.height // k)
        shrink = lambda a: cv2.resize(a, size, interpolation=cv2.INTER_LINEAR)  # noqa: E731
        self.coarse = {"t_near": shrink(self.t_near), "t_far": shrink(self.t_far), "ax": self.ax, "ay": self.ay,
                       "bx": shrink(self.bx), "by": shrink(self.by), "dz": shrink(self.dz)}
        self.relevant = self._relevant_parameters()
        self.geometry_cache: OrderedDict[tuple, tuple] = OrderedDict()  # least recently used first
        axis = camera.T_head_cam[:3, 2]
        cos_axis = np.clip(self.dx * axis[0] + self.dy * axis[1] + self.dz * axis[2], 0, 1)
        self.vignette = (cos_axis ** 4).astype(np.float32)
        rng = np.random.default_rng([identity.texture_seed, 0 if domain == "real" else 1])
        self.texture = self._skin_texture(rng)
        x_cam = camera.T_head_cam[:3, 0]
        self.leds = [camera.T_head_cam[:3, 3] + side * 0.006 * x_cam for side in (-1.0, 1.0)]
        self.led_axis = axis
        self.blur_sigma = 0.004 * camera.width
        self.eye_static = {side: self._eye_static(side) for side in self.eye_sides}
        self.gain = 1.0
        self.glint_level = 0.0
        self.glint_level = 4.0 * self._irradiance_p99()
        self.gain = self._auto_exposure()

    # ---- set-up ---------------------------------------------------------------------------------
    def _skin_texture(self, rng):
        """Albedo variation on the face grid: blotches and pores, stronger in visible light than in IR
        (at ~850 nm skin pigment shows little contrast)."""
        shape = self.X.shape
        tex = np.zeros(shape, np.float32)
        for scale, weight in ((40, 0.5), (12, 0.3), (3, 0.2)):
            small = rng.standard_normal((max(2, shape[0] // scale), max(2, shape[1] // scale))).astype(np.float32)
            tex += weight * cv2.resize(small, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
        amplitude = 0.03 if self.domain == "real" else 0.12
        return (1.0 + amplitude * tex).astype(np.float32)

    def _relevant_parameters(self) -> np.ndarray:
        """Indices of the expression parameters that change this camera's part of the face surface
        (an eye camera does not see the jaw); found by moving each one from neutral."""
        neutral = np.zeros(len(INDEX))
        h0, m0 = face_height(self.X, self.Y, neutral, self.idt)
        relevant = []
        for i in range(len(INDEX)):
            s = neutral.copy()
            s[i] = 1.0
            h, m = face_height(self.X, self.Y, s, self.idt)
            if np.abs(h - h0).max() > 1e-5 or (m != m0).any():
                relevant.append(i)
        return np.array(relevant, int)

    def _geometry(self, s):
        """The face's hits for expression s, cached on the quantized parameters this camera can see:
        consecutive frames of a camera that sees no moving part of the face reuse their geometry."""
        q = np.round(s[self.relevant] / GEOMETRY_CACHE_STEP).astype(int)
        key = tuple(q.tolist())
        hit = self.geometry_cache.get(key)
        if hit is None:
            sq = s.copy()
            sq[self.relevant] = q * GEOMETRY_CACHE_STEP
            h, mat_grid = face_height(self.X, self.Y, sq, self.idt)
            t, n, px, py = self._face_hit(h)
            labels = cv2.remap(mat_grid, px, py, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
            labels = np.where(np.isfinite(t), labels, BACKGROUND).astype(np.uint8)
            tex = cv2.remap(self.texture, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            hit = (t, n, labels, tex)
            self.geometry_cache[key] = hit
            if len(self.geometry_cache) > GEOMETRY_CACHE_SIZE:
                self.geometry_cache.popitem(last=False)
        else:
            self.geometry_cache.move_to_end(key)
        return hit

    def _eye_static(self, side):
        """Hits of every ray on the lid shell and the eyeball, fixed for the session."""
        centre = np.array([side * self.idt.ipd / 2, 0.0, 0.0])
        R_lid = self.idt.eye_radius + LID_MARGIN
        t_lid = _sphere(self.o, self.dx, self.dy, self.dz, centre, R_lid)
        finite = np.isfinite(t_lid)
        tl = np.where(finite, t_lid, 0)
        q = [self.o[k] + tl * d - centre[k] for k, d in enumerate((self.dx, self.dy, self.dz))]
        in_region = finite & (q[2] / R_lid > np.cos(LID_REGION))
        theta = np.arctan2(q[0], q[2]).astype(np.float32)
        phi = np.arcsin(np.clip(q[1] / R_lid, -1, 1)).astype(np.float32)
        t_ball = _sphere(self.o, self.dx, self.dy, self.dz, centre, self.idt.eye_radius)
        # Rays that can see the eye at all: everything else skips the per-frame eye work.
        idx = np.nonzero(in_region.ravel())[0]
        return {"centre": centre, "R_lid": R_lid, "t_lid": t_lid, "in_region": in_region, "theta": theta,
                "phi": phi, "t_ball": t_ball, "idx": idx,
                "n_lid": [np.where(finite, c / R_lid, 0).astype(np.float32) for c in q]}

    def _irradiance_p99(self):
        """Brightest diffuse irradiance of the neutral face; glints are a few times that (a mirror
        reflection of the LED saturates the sensor)."""
        image, labels = self._render_linear(np.zeros(len(INDEX)))
        return float(np.percentile(image[labels != BACKGROUND], 99)) if (labels != BACKGROUND).any() else 1.0

    def _auto_exposure(self):
        """A fixed exposure for the session, as a camera's auto-exposure settles on a neutral face:
        the 98th percentile of the neutral image maps to 200 of 255 (real: the lids nearest the LEDs
        and the glints may saturate, as they do in headset IR images); a rendering is exposed so that
        its brightest diffuse surface (sclera, teeth) stays below white (99.9th percentile at 225)."""
        neutral = np.zeros(len(INDEX))
        image, _ = self._render_linear(neutral)
        target, percentile = (200.0, 98) if self.domain == "real" else (225.0, 99.9)
        return target / max(float(np.percentile(image, percentile)), 1e-6)

    # ---- geometry -------------------------------------------------------------------------------
    def _face_hit(self, h):
        """First hit of every ray on the height field. Rays are marched from the top of the face's slab
        until they pass below the surface, then the crossing is refined by bisection; marching finds the
        first hit, so the face occludes itself correctly (a nose in front of a cheek). This is done on
        every GEOMETRY_STRIDE-th ray and the hit coordinates are interpolated for the others; materials
        and normals are then looked up per pixel, so material edges stay sharp."""
        c = self.coarse
        o = self.o
        step = (c["t_far"] - c["t_near"]) / MARCH_STEPS
        lo = c["t_near"].copy()
        hi = np.full_like(lo, np.inf)
        prev = lo
        for i in range(1, MARCH_STEPS + 1):
            t = c["t_near"] + i * step
            hv = cv2.remap(h, c["ax"] + t * c["bx"], c["ay"] + t * c["by"], cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE)
            first = (o[2] + t * c["dz"] < hv) & np.isinf(hi)
            lo = np.where(first, prev, lo)
            hi = np.where(first, t, hi)
            prev = t
        hit = np.isfinite(hi)
        hi = np.where(hit, hi, lo)
        for _ in range(BISECTIONS):
            mid = 0.5 * (lo + hi)
            hv = cv2.remap(h, c["ax"] + mid * c["bx"], c["ay"] + mid * c["by"], cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE)
            below = o[2] + mid * c["dz"] < hv
            hi = np.where(below, mid, hi)
            lo = np.where(below, lo, mid)
        t = 0.5 * (lo + hi)
        px, py = c["ax"] + t * c["bx"], c["ay"] + t * c["by"]
        inside = hit & (px >= 0) & (py >= 0) & (px <= self.X.shape[1] - 1) & (py <= self.X.shape[0] - 1)
        # To every pixel: the hit's ray parameter, and where on the grid it lands.
        size = (self.camera.width, self.camera.height)
        t_full = cv2.resize(np.where(inside, t, 0).astype(np.float32), size, interpolation=cv2.INTER_LINEAR)
        hit_full = cv2.resize(inside.astype(np.float32), size, interpolation=cv2.INTER_LINEAR) > 0.5
        px = self.ax + t_full * self.bx
        py = self.ay + t_full * self.by
        gy, gx = np.gradient(h, self.cell)
        nx = -cv2.remap(gx, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        ny = -cv2.remap(gy, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        norm = np.sqrt(nx * nx + ny * ny + 1)
        return np.where(hit_full, t_full, np.float32(np.inf)), [nx / norm, ny / norm, 1 / norm], px, py

    def _eye(self, eye: Eye, st: dict, t, n, labels, cornea_n):
        """Composites the eye over the face: lids where the shell is in front and outside the opening;
        cornea, iris, pupil and sclera through the opening. Works on the rays that can see the eye."""
        idx = st["idx"]
        tf, lab = t.ravel(), labels.ravel()
        t_lid = st["t_lid"].ravel()[idx]
        front = t_lid < tf[idx]
        theta, phi = st["theta"].ravel()[idx], st["phi"].ravel()[idx]
        shape = np.clip(1 - (theta / FISSURE_HALF_WIDTH) ** 2, 0, 1)
        in_fissure = np.abs(theta) < FISSURE_HALF_WIDTH
        opening = front & in_fissure & (phi < eye.upper * shape) & (phi > eye.lower * shape)
        covered = front & ~opening
        lash = covered & in_fissure & (phi >= eye.upper * shape) & (phi < eye.upper * shape + 0.06)

        o = self.o
        dx, dy, dz = (a.ravel()[idx] for a in (self.dx, self.dy, self.dz))
        g = eye.gaze
        cc = eye.centre + CORNEA_OFFSET * g
        t_c = _sphere(o, dx, dy, dz, cc, CORNEA_RADIUS)
        tc0 = np.where(np.isfinite(t_c), t_c, 0)
        pc = [o[k] + tc0 * d for k, d in enumerate((dx, dy, dz))]
        on_cap = np.isfinite(t_c) & (sum((pc[k] - eye.centre[k]) * g[k] for k in range(3)) > IRIS_DEPTH)
        t_b = st["t_ball"].ravel()[idx]
        tb0 = np.where(np.isfinite(t_b), t_b, 0)
        pb = [o[k] + tb0 * d for k, d in enumerate((dx, dy, dz))]
        on_ball = np.isfinite(t_b) & (sum((pb[k] - eye.centre[k]) * g[k] for k in range(3)) <= IRIS_DEPTH)
        use_cap = opening & on_cap & (~on_ball | (t_c < t_b))
        use_ball = opening & on_ball & ~use_cap
        # Iris and pupil on the iris plane, seen through the cornea (no refraction).
        denom = dx * g[0] + dy * g[1] + dz * g[2]
        t_i = (IRIS_DEPTH - np.dot(o - eye.centre, g)) / np.where(np.abs(denom) > 1e-6, denom, -1e-6)
        pupil = eye.pupil_centre
        radial2 = sum((o[k] + t_i * d - pupil[k]) ** 2 for k, d in enumerate((dx, dy, dz)))
        limbus = np.sqrt(eye.R ** 2 - IRIS_DEPTH ** 2)
        iris_label = np.where(radial2 < eye.pupil_radius ** 2, PUPIL,
                              np.where(radial2 < min(eye.iris_radius, limbus) ** 2, IRIS, SCLERA))

        new_t = np.where(covered, t_lid, np.where(use_cap, t_c, np.where(use_ball, t_b, tf[idx])))
        new_lab = np.where(covered, np.where(lash, LASH, LID),
                           np.where(use_cap, iris_label, np.where(use_ball, SCLERA, lab[idx])))
        tf, lab = tf.copy(), lab.copy()
        tf[idx], lab[idx] = new_t, new_lab
        nl = [c.ravel()[idx] for c in st["n_lid"]]
        nb = [(pb[k] - eye.centre[k]) / eye.R for k in range(3)]
        cornea_n = [c.ravel().copy() for c in cornea_n]
        n_out = []
        for k in range(3):
            nk = n[k].ravel().copy()
            nk[idx] = np.where(covered, nl[k], np.where(use_ball, nb[k], np.where(use_cap, g[k], nk[idx])))
            n_out.append(nk.reshape(t.shape))
            cornea_n[k][idx] = np.where(use_cap, (pc[k] - cc[k]) / CORNEA_RADIUS, cornea_n[k][idx])
            cornea_n[k] = cornea_n[k].reshape(t.shape)
        return tf.reshape(t.shape), n_out, lab.reshape(t.shape).astype(np.uint8), cornea_n

    # ---- one frame ------------------------------------------------------------------------------
    def _hits(self, s):
        """Per pixel: ray parameter of the first surface (inf: none), normal, material, skin texture and
        the cornea's normal (eyes composited over the face)."""
        t, n, labels, tex = self._geometry(s)
        cornea_n = None
        if self.eye_sides:
            cornea_n = [np.zeros(t.shape, np.float32) for _ in range(3)]
            for side in self.eye_sides:
                eye = Eye(self.idt, side, s)
                t, n, labels, cornea_n = self._eye(eye, self.eye_static[side], t, n, labels, cornea_n)
        return t, n, labels, tex, cornea_n

    def surface(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What this camera sees of the face for expression s, as geometry: the first surface point of
        every pixel's ray (head frame, [H, W, 3]) and whether the ray hits the face at all."""
        t = self._hits(s)[0]
        hit = np.isfinite(t)
        t0 = np.where(hit, t, 0)
        return np.stack([self.o[k] + t0 * d for k, d in enumerate((self.dx, self.dy, self.dz))], axis=-1), hit

    def _render_linear(self, s):
        t, n, labels, tex, cornea_n = self._hits(s)
        t0 = np.where(np.isfinite(t), t, 0)
        p = [self.o[k] + t0 * d for k, d in enumerate((self.dx, self.dy, self.dz))]
        return self.gain * self._shade(p, n, labels, tex, cornea_n), labels

    def render(self, s: np.ndarray, rng: np.random.Generator, exposure: float = 1.0):
        """One frame: (image float32 on the 0..255 scale before quantization, material labels uint8)."""
        image, labels = self._render_linear(s)
        return self._sensor(image, rng, exposure), labels

    # ---- light ----------------------------------------------------------------------------------
    def _albedo(self, labels, tex):
        idt = self.idt
        if self.domain == "real":
            table = {SKIN: idt.skin_ir, LIP: idt.skin_ir * 0.85, BROW: idt.skin_ir * 0.55, TEETH: 0.8, TONGUE: 0.45,
                     CAVITY: 0.04, LID: idt.skin_ir, LASH: 0.12, SCLERA: 0.65, IRIS: idt.iris_ir, PUPIL: 0.02}
        else:
            skin = gray(idt.skin_rgb)
            table = {SKIN: skin, LIP: gray(idt.lip_rgb), BROW: gray(idt.brow_rgb), TEETH: 0.85, TONGUE: 0.42,
                     CAVITY: 0.03, LID: skin * 0.95, LASH: 0.06, SCLERA: 0.85, IRIS: gray(idt.iris_rgb), PUPIL: 0.04}
        lut = np.zeros(len(MATERIAL_NAMES), np.float32)
        for k, v in table.items():
            lut[k] = v
        albedo = lut[labels]
        skinlike = (labels == SKIN) | (labels == LIP) | (labels == LID)
        return np.where(skinlike, albedo * tex, albedo)

    def _shade(self, p, n, labels, tex, cornea_n):
        albedo = self._albedo(labels, tex)
        if self.headset_light:
            E = np.zeros(labels.shape, np.float32)
            spec = np.zeros(labels.shape, np.float32)
            cap = None if cornea_n is None else np.nonzero((cornea_n[2] != 0) | (cornea_n[0] != 0))
            for led in self.leds:
                L = [np.float32(led[k]) - p[k] for k in range(3)]
                inv2 = 1 / (L[0] * L[0] + L[1] * L[1] + L[2] * L[2])
                inv = np.sqrt(inv2)
                ax = self.led_axis
                cos_beam = -(L[0] * ax[0] + L[1] * ax[1] + L[2] * ax[2]) * inv
                lambert = (n[0] * L[0] + n[1] * L[1] + n[2] * L[2]) * inv
                E += np.maximum(lambert, 0) * np.square(np.maximum(cos_beam, 0)) * inv2
                if cap is not None and len(cap[0]):
                    # Glints: the LED mirrored in the cornea, seen from the camera (Phong, exponent 600).
                    Lc = [c[cap] * inv[cap] for c in L]
                    nc = [c[cap] for c in cornea_n]
                    ndl = nc[0] * Lc[0] + nc[1] * Lc[1] + nc[2] * Lc[2]
                    rdv = -sum((2 * ndl * nc[k] - Lc[k]) * d[cap] for k, d in enumerate((self.dx, self.dy, self.dz)))
                    spec[cap] += np.where(ndl > 0, np.exp(600 * np.log(np.clip(rdv, 1e-6, 1))), 0)
            radiance = albedo * E
            # Light scattered under the skin softens its shading (IR penetrates deeper than visible).
            skin = ((labels == SKIN) | (labels == LIP) | (labels == LID)).astype(np.float32)
            num = cv2.GaussianBlur(radiance * skin, (0, 0), self.blur_sigma)
            den = cv2.GaussianBlur(skin, (0, 0), self.blur_sigma)
            radiance = np.where(skin > 0, num / np.maximum(den, 1e-3), radiance)
            if cap is not None:
                radiance += spec * self.glint_level
            return radiance * self.vignette
        lights = (((0.0, 0.3, 1.0), 0.55), ((0.7, 0.2, 0.7), 0.25), ((-0.7, 0.2, 0.7), 0.25))
        shading = np.full(labels.shape, 0.25, np.float32)
        for direction, weight in lights:
            d = np.asarray(direction) / np.linalg.norm(direction)
            shading += weight * np.clip(n[0] * d[0] + n[1] * d[1] + n[2] * d[2], 0, 1)
        occluded = (labels == CAVITY) | (labels == TONGUE) | (labels == TEETH)
        shading = np.where(occluded, shading * 0.45, shading)
        return albedo * shading

    def _sensor(self, image, rng, exposure):
        noise = rng.standard_normal(image.shape, dtype=np.float32)
        if self.domain == "real":
            image *= np.float32(exposure)
            # Shot noise (0.6 DN² per DN of signal) and read noise of 2.5 DN.
            noise *= np.sqrt(np.maximum(image, 0) * np.float32(0.6) + np.float32(2.5 ** 2))
            image += noise
            return image
        image = cv2.GaussianBlur(image, (0, 0), 0.6)
        noise *= np.float32(1.2)
        image += noise
        return image
