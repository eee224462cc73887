# SPDX-License-Identifier: Apache-2.0
"""The headset encoder E of §5.1.

"for each of the three types of headset images (lower mouth, left eye, right eye), we create a
three-branch network with each branch containing eight stride-2 convolutions with each convolution
followed by a leaky ReLU with 0.2 leakiness. The number of output channels for the first layer is 64
and doubles every other convolutional layer. The three branches are then concatenated together and
two fully-connected layers are used to output mu_y and log sigma_y." (paper §5.1). No normalization
layers.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import torch
from hmdtrack import ROLES
from torch import nn

CONV_LAYERS = 8
LEAKINESS = 0.2
MODALITIES = ("synthetic", "real")  # the conditioning variable R of §5.1: 0 synthetic, 1 real
PIXEL_STD_FLOOR = 0.1  # in normalized input units (≈ 13 DN of 255): a pixel that hardly varies is not amplified
LOG_FLOOR = 0.02  # default: added to intensities in [0, 1] before the log, so that dark pixels' noise is tamed
CONTRAST_FLOOR = 0.03  # log units: local contrast normalization does not amplify a region flatter than this
SESSION_FLOOR = 0.1  # log units: session normalization does not amplify a session whose images hardly vary


def conv_output_side(side: int, kernel_size: int, layers: int = CONV_LAYERS) -> int:
    """Spatial side after `layers` stride-2 convolutions with padding (k-1)//2; 0 if it vanishes."""
    padding = (kernel_size - 1) // 2
    for _ in range(layers):
        side = (side + 2 * padding - kernel_size) // 2 + 1
        if side < 1:
            return 0
    return side


def reached_taps(side: int, kernel_size: int, stride: int, padding: int) -> tuple[int, int]:
    """The first and last kernel taps, along one axis, that reach the input of a convolution over `side`
    samples; the taps outside them only ever multiply the zero padding. Deep in a branch the image has
    shrunk to a pixel or two: at 64×64 the last two 3×3 convolutions see 1×1 maps, where only the centre
    tap sees the image."""
    out = (side + 2 * padding - kernel_size) // stride + 1
    taps = [t for t in range(kernel_size) if any(0 <= o * stride - padding + t < side for o in range(out))]
    return taps[0], taps[-1]


def without_padding_taps(encoder: HeadsetEncoder) -> HeadsetEncoder:
    """A copy of `encoder` that computes the same, each convolution's kernel cut to the taps that reach its
    input (`reached_taps`) — what the exported graph carries: the taps cut multiply only zeros, so every
    output is the same sum less its zero terms. At the shipped 64×64, width 16, that leaves the package's
    float encoder a third of its size (models/README.md, session 19). A convolution stays as it is where
    the cut would change its output's size."""
    pruned = copy.deepcopy(encoder)
    for role, branch in pruned.branches.items():
        sides = encoder.input_sizes[role]
        for i, conv in enumerate(branch.layers):
            if not isinstance(conv, nn.Conv2d):
                continue
            axes = list(zip(sides, conv.kernel_size, conv.stride, conv.padding))
            outs = tuple((n + 2 * p - k) // s + 1 for n, k, s, p in axes)
            first, last = zip(*(reached_taps(*axis) for axis in axes))
            kernel = tuple(b - a + 1 for a, b in zip(first, last))
            # The first reached tap is at most the padding (the tap at the padding reaches sample 0).
            padding = tuple(p - a for (_, _, _, p), a in zip(axes, first))
            same_size = all((n + 2 * q - k) // s + 1 == o for (n, _, s, _), k, q, o in zip(axes, kernel, padding, outs))
            if kernel != conv.kernel_size and same_size:
                cut = nn.Conv2d(conv.in_channels, conv.out_channels, kernel, stride=conv.stride, padding=padding)
                with torch.no_grad():
                    cut.weight.copy_(conv.weight[:, :, first[0]:last[0] + 1, first[1]:last[1] + 1])
                    cut.bias.copy_(conv.bias)
                branch.layers[i] = cut
            sides = outs
    return pruned


def branch_channels(base_width: int, layers: int = CONV_LAYERS) -> list[int]:
    """Output channels per layer: base, base, 2·base, 2·base, 4·base, ... (doubling every other layer)."""
    return [base_width * 2 ** (i // 2) for i in range(layers)]


class Branch(nn.Module):
    """Eight stride-2 convolutions, each followed by LeakyReLU(0.2)."""

    def __init__(self, height: int, width: int, base_width: int, kernel_size: int):
        super().__init__()
        out_h, out_w = conv_output_side(height, kernel_size), conv_output_side(width, kernel_size)
        if out_h == 0 or out_w == 0:
            raise ValueError(
                f"input {width}x{height} vanishes after {CONV_LAYERS} stride-2 convolutions with kernel "
                f"{kernel_size}: use a larger input (kernel 4 needs a side of 256) or kernel_size=3"
            )
        layers: list[nn.Module] = []
        c_in = 1
        for c_out in branch_channels(base_width):
            layers += [nn.Conv2d(c_in, c_out, kernel_size, stride=2, padding=(kernel_size - 1) // 2),
                       nn.LeakyReLU(LEAKINESS)]
            c_in = c_out
        self.layers = nn.Sequential(*layers)
        self.out_features = c_in * out_h * out_w

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.flatten(self.layers(x), 1)


def gaussian_taps(sigma: float) -> np.ndarray:
    """A normalized 1-D Gaussian of standard deviation `sigma` pixels, radius ceil(3 sigma)."""
    radius = max(1, math.ceil(3.0 * sigma))
    t = np.arange(-radius, radius + 1, dtype=np.float64)
    w = np.exp(-0.5 * (t / sigma) ** 2)
    return (w / w.sum()).astype(np.float32)


def blur_matrix(n: int, taps: np.ndarray) -> np.ndarray:
    """The n×n matrix of a 1-D convolution with `taps` over n samples mirrored at both ends without
    repeating the end sample (numpy's and OpenCV's "reflect 101"): blurred = M @ x."""
    r = len(taps) // 2
    if r >= n:
        raise ValueError(f"a blur of radius {r} needs more than {n} samples")
    M = np.zeros((n, n), np.float64)
    for i in range(n):
        for t, w in enumerate(taps):
            j = i + t - r
            j = -j if j < 0 else (2 * (n - 1) - j if j >= n else j)
            M[i, j] += w
    return M.astype(np.float32)


def pixel_statistics(x: np.ndarray, floor: float = PIXEL_STD_FLOOR) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel mean and spread of images x [N, 1, H, W]: (mean [1, H, W], sqrt(var + floor²) [1, H, W])."""
    x = np.asarray(x, dtype=np.float64)
    return x.mean(axis=0).astype(np.float32), np.sqrt(x.var(axis=0) + floor * floor).astype(np.float32)


def set_modality_statistics(module: nn.Module, prefix: str, role: str, modality: str, mean, spread) -> None:
    """Copies one modality's per-pixel mean and spread ([1, H, W] each) into `module`'s buffers
    `{prefix}_mean_{role}` and `{prefix}_spread_{role}` ([2, 1, H, W], indexed by MODALITIES)."""
    k = MODALITIES.index(modality)
    with torch.no_grad():
        getattr(module, f"{prefix}_mean_{role}")[k].copy_(torch.as_tensor(mean))
        getattr(module, f"{prefix}_spread_{role}")[k].copy_(torch.as_tensor(spread))


def standardize_by_modality(x: torch.Tensor, mean: torch.Tensor, spread: torch.Tensor,
                            R: torch.Tensor | None) -> torch.Tensor:
    """(x − mean_R) / spread_R per pixel with each image's modality's statistics ([2, 1, H, W]); R [N]
    (0 synthetic, 1 real), None: all real."""
    if R is None:
        return (x - mean[1:2]) / spread[1:2]
    k = R.long().view(-1)
    return (x - mean[k]) / spread[k]


def session_spread(mean: torch.Tensor, square: torch.Tensor, floor: float = SESSION_FLOOR) -> torch.Tensor:
    """The spread s of a session from the per-pixel means of h and h² ([K, 1, H, W]): sqrt(mean over pixels
    of max(square − mean², 0) + floor²), [K, 1, 1, 1]."""
    # relu(v), not clamp(v, min=0): the same, and its ONNX export carries its shape.
    variance = torch.relu(square - mean * mean).mean(dim=(1, 2, 3), keepdim=True)
    return torch.sqrt(variance + floor * floor)


def session_statistics(h: torch.Tensor, floor: float = SESSION_FLOOR) -> tuple[torch.Tensor, torch.Tensor]:
    """One session's statistics of its transformed images h [N, 1, H, W]: (the per-pixel mean [1, 1, H, W],
    the spread `session_spread` [1, 1, 1, 1])."""
    mean = h.mean(dim=0, keepdim=True)
    return mean, session_spread(mean, (h * h).mean(dim=0, keepdim=True), floor)


def session_standardize(h: torch.Tensor, mean: torch.Tensor, square: torch.Tensor, frames: torch.Tensor,
                        floor: float = SESSION_FLOOR, reference: torch.Tensor | None = None,
                        weight: torch.Tensor | None = None) -> torch.Tensor:
    """(h − c) / s with the statistics of the session's earlier frames and h itself: m and q the running
    means of h and h² over the n earlier frames and this one, m = (n·mean + h) / (n + 1), q likewise from
    `square`, s = sqrt(mean over pixels of max(q − m², 0) + floor²); the centre c is m, or with a session
    `reference` (the mean h of a neutral hold) c = m + w·(reference − m), `weight` w 1 once the session has
    a reference and 0 before. h [N, 1, H, W]; mean, square (and reference) [1, 1, H, W] and frames (n, and
    w) one element, every frame with the same earlier statistics — what the deployed encoder computes (the
    runtime keeps mean, square, n and the reference; docs/model-package.md) — or each frame with its own:
    [N, 1, H, W] and N elements."""
    n = frames.reshape(-1, 1, 1, 1)
    m = (n * mean + h) / (n + 1)
    q = (n * square + h * h) / (n + 1)
    centre = m if reference is None else m + weight.reshape(-1, 1, 1, 1) * (reference - m)
    return (h - centre) / session_spread(m, q, floor)


def neutral_references(h: torch.Tensor, neutral: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Each frame's session reference and its weight, as the runtime keeps them for one session h [N, 1, H, W]
    in time order, `neutral` [N] marking the frames run during a neutral hold: the reference is the mean h of
    the current hold's frames before this one (a hold that starts anew replaces it), its weight 1 once
    there is one and 0 before. ([N, 1, H, W], [N])."""
    reference, weight = torch.zeros_like(h), torch.zeros(len(h), dtype=h.dtype)
    current, count, holding = torch.zeros_like(h[:1]), 0, False
    for t in range(len(h)):
        if count:
            reference[t], weight[t] = current[0], 1.0
        if bool(neutral[t]):
            if not holding:
                current, count = torch.zeros_like(h[:1]), 0
            current = (count * current + h[t:t + 1]) / (count + 1)
            count += 1
        holding = bool(neutral[t])
    return reference, weight


def causal_session_standardize(h: torch.Tensor, floor: float = SESSION_FLOOR,
                               neutral: torch.Tensor | None = None, median: bool = False) -> torch.Tensor:
    """`session_standardize` of every frame of one session h [N, 1, H, W] in time order, each with the
    statistics of the frames up to it: what the runtime feeds the encoder frame after frame (in double,
    as the runtime keeps them). With `neutral` [N] (the frames run during a neutral hold) each frame is
    centred on its session reference once it has one (`neutral_references`); with `median`, on the per-pixel
    median of the frames up to it (torch's median: the lower of the two middle values; HeadsetEncoder's
    ``session_median``, an experiment no runtime runs)."""
    x = h.double()
    earlier = torch.arange(len(x), dtype=x.dtype)  # n of each frame

    def before(v):  # the mean of v over each frame's earlier frames (0 for the first)
        sums = torch.cat([torch.zeros_like(v[:1]), torch.cumsum(v, dim=0)[:-1]])
        return sums / earlier.clamp(min=1).view(-1, 1, 1, 1)

    reference = weight = None
    if median:
        reference = torch.stack([x[:t + 1].median(dim=0).values for t in range(len(x))])
        weight = torch.ones(len(x), dtype=x.dtype)
    elif neutral is not None:
        reference, weight = neutral_references(x, torch.as_tensor(neutral, dtype=torch.bool))
    return session_standardize(x, before(x), before(x * x), earlier, floor, reference, weight).to(h.dtype)


def session_cameras(option: str, cameras, session_normalization: bool,
                    normalization: str = "session_normalization") -> tuple[str, ...]:
    """The cameras an option centres otherwise than on the session's mean (`session_reference`, `session_median`),
    in ROLES order; refused by the option's name if one is unknown or the encoder is not session-normalized."""
    unknown = sorted(set(cameras) - set(ROLES))
    if unknown:
        raise ValueError(f"{option}: unknown cameras {unknown}, expected some of {list(ROLES)}")
    if cameras and not session_normalization:
        raise ValueError(f"{option} needs {normalization} (it is the centre of the session's standardization)")
    return tuple(r for r in ROLES if r in cameras)


class HeadsetEncoder(nn.Module):
    """E(H_t) -> (mu_y, log sigma_y). Inputs are [N, 1, H, W] float tensors, normalized as the package says.

    ``base_width=64, input_size=256, kernel_size=4`` is the paper's network (3.3 GFLOP per headset
    frame); smaller widths and inputs trade accuracy for speed and size.

    Before the first convolution each image is standardized per pixel with the statistics of its
    modality: x' = (x − mean_R(p)) / spread_R(p), measured on the training frames of that modality
    (buffers, identity until `set_pixel_statistics`). The headset's near-field IR LEDs light the face
    with a fixed hot spot that the capture rig's distant lights do not; it multiplies every real image
    alike, so dividing by each modality's own per-pixel spread takes most of the photometric gap out
    before any weight sees it, and the shared weights see the two modalities alike, which is what
    §5.1's alignment rests on ("weight sharing across similar modalities tends to preserve
    semantics"). It is a fixed input affine, not a normalization layer: nothing is learned or batched.
    `forward` without R standardizes as real frames: the deployed encoder runs on the headset's.

    With ``highpass_sigma`` > 0 each image first goes to the log of its intensity minus that log
    blurred by a Gaussian of ``highpass_sigma`` pixels (`log_highpass`): intensity is reflectance
    times illumination, and the two modalities' illuminations differ smoothly — the LEDs' near-field
    falloff, vignetting and exposure in the headset, the rig's distant lights — so the log turns them
    into smooth additive terms, which the high-pass takes out, leaving the edges the face's geometry
    makes (lids, iris, pupil, lips, teeth) in both. Fixed, like the standardization that follows it.

    With ``contrast_sigma`` > 0 as well, the high-passed image h is then divided by its local RMS,
    h / sqrt(G(h²) + 0.03²), G a Gaussian of ``contrast_sigma`` pixels (`local_contrast`): an edge's
    strength is the albedo step or the shading across it, which the modalities disagree on (red lips
    against skin under visible light, hardly any step under IR), where its place and shape — the
    geometry — they share; normalized, a faint IR lip margin weighs as much as the rig's strong one.

    With ``session_normalization`` the transformed image h is standardized with the statistics of its own
    session instead of its modality's: x' = (h − m) / s, m the per-pixel mean of h over the session's
    frames, s one spread per camera (the root of the per-pixel variances' mean, with a floor of
    ``session_floor``). What stays the same through a session — the person's face, the headset's light on
    it, where the headset sits — is taken out, in both modalities alike, and what is left is how the face
    moves. Training standardizes each recording with its whole statistics (train._seen); the deployed
    encoder with those of the frames so far, the current one included (`session_standardize`,
    `encode_session`): the runtime keeps them (docs/model-package.md). One spread per camera, not one per
    pixel: a static pixel of a dark real frame holds only the camera's noise, which per-pixel spreads
    would raise to the moving edges' level. Measured in models/README.md (session 11).

    With ``session_reference`` (roles; needs session normalization) those cameras' images are centred on
    the session's *reference* instead of its mean: the mean h over a neutral hold, the wearer's face at
    rest, looking straight ahead, for a moment (as an eye tracker's calibration asks). A centre at the mean
    leaves the encoder blind to where the face rests in that session (models/README.md, session 14's
    bound); the reference tells it. The spread stays the session's. Training centres each recording on
    its hold's frames (FrameSet.neutral); the runtime on the hold the integrator marks, or the recording's
    (`neutral_references`, docs/model-package.md).

    With ``session_median`` (roles; an experiment, models/README.md, session 27) those cameras' images are
    centred on the per-pixel median of the session's h instead of its mean (the running median of the
    frames so far in `encode_session`): a face that rests most of the time is nearer its median than its
    mean. No package can carry it: the runtime keeps no running median, and `hmdtrack export` refuses it.
    """

    def __init__(self, input_sizes: dict[str, tuple[int, int]] | None = None, base_width: int = 64,
                 latent_dim: int = 256, kernel_size: int = 4, highpass_sigma: float = 0.0,
                 contrast_sigma: float = 0.0, input_normalization: tuple[float, float] = (0.5, 0.5),
                 log_floor: float = LOG_FLOOR, session_normalization: bool = False,
                 session_floor: float = SESSION_FLOOR, session_reference: tuple[str, ...] = (),
                 session_median: tuple[str, ...] = ()):
        super().__init__()
        input_sizes = input_sizes or {role: (256, 256) for role in ROLES}
        if set(input_sizes) != set(ROLES):
            raise ValueError(f"input_sizes must give (height, width) for each of {ROLES}")
        self.input_sizes = {role: tuple(input_sizes[role]) for role in ROLES}
        self.base_width = base_width
        self.kernel_size = kernel_size
        self.latent_dim = latent_dim
        self.highpass_sigma = float(highpass_sigma)
        self.contrast_sigma = float(contrast_sigma)
        self.log_floor = float(log_floor)
        self.session_normalization = bool(session_normalization)
        self.session_floor = float(session_floor)
        if not self.session_floor > 0:
            raise ValueError(f"session_floor must be positive, got {session_floor}")
        self.session_reference = session_cameras("session_reference", session_reference, self.session_normalization)
        self.session_median = session_cameras("session_median", session_median, self.session_normalization)
        if set(session_median) & set(session_reference):
            raise ValueError("a camera is centred on its session's reference or on its median, not both")
        if not self.log_floor > 0:
            raise ValueError(f"log_floor must be positive, got {log_floor}")
        self.input_normalization = (float(input_normalization[0]), float(input_normalization[1]))
        if self.contrast_sigma > 0 and self.highpass_sigma <= 0:
            raise ValueError("contrast_sigma needs highpass_sigma: local contrast is that of the log high-pass")
        # Each blur as two matrix products (rows, then columns), the mirrored borders folded in: ONNX
        # Runtime runs a 64×64 product in microseconds, where a one-channel convolution with padding
        # ops took 0.3 ms of a 0.45 ms encoder run (measured). Derived, not saved.
        for name, option, sigma in (("blur", "highpass_sigma", self.highpass_sigma),
                                    ("contrast", "contrast_sigma", self.contrast_sigma)):
            if sigma <= 0:
                continue
            taps = gaussian_taps(sigma)
            smallest = min(min(s) for s in self.input_sizes.values())
            if len(taps) // 2 >= smallest:
                raise ValueError(f"{option} {sigma:g} px: the blur's radius {len(taps) // 2} is not smaller than "
                                 f"the {smallest}-pixel input")
            for role, (h, w) in self.input_sizes.items():
                self.register_buffer(f"{name}_rows_{role}", torch.from_numpy(blur_matrix(h, taps)),
                                     persistent=False)
                self.register_buffer(f"{name}_cols_{role}", torch.from_numpy(blur_matrix(w, taps).T.copy()),
                                     persistent=False)
        self.branches = nn.ModuleDict(
            {role: Branch(*self.input_sizes[role], base_width, kernel_size) for role in ROLES}
        )
        for role in ROLES:
            shape = (len(MODALITIES), 1, *self.input_sizes[role])
            self.register_buffer(f"pixel_mean_{role}", torch.zeros(shape))
            self.register_buffer(f"pixel_spread_{role}", torch.ones(shape))
        features = sum(b.out_features for b in self.branches.values())
        self.fc_mu = nn.Linear(features, latent_dim)
        self.fc_log_sigma = nn.Linear(features, latent_dim)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """He initialization for LeakyReLU(0.2), so activations keep their scale through the eight
        layers (PyTorch's default init shrinks them layer by layer, and y barely depends on H)."""
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, a=LEAKINESS, nonlinearity="leaky_relu")
                nn.init.zeros_(m.bias)

    def set_pixel_statistics(self, role: str, modality: str, mean: np.ndarray, spread: np.ndarray) -> None:
        """Sets the per-pixel standardization of one role's images of one modality ([1, H, W] each)."""
        set_modality_statistics(self, "pixel", role, modality, mean, spread)

    def _role_of(self, x: torch.Tensor, role: str | None, what: str) -> str:
        if role is not None:
            return role
        role = next((r for r in ROLES if self.input_sizes[r] == tuple(x.shape[-2:])), None)
        if role is None:
            raise ValueError(f"{what}: no input of size {tuple(x.shape[-2:])} (the roles' are {self.input_sizes})")
        return role

    def log_highpass(self, x: torch.Tensor, role: str | None = None) -> torch.Tensor:
        """log(I + log_floor) minus its Gaussian blur (reflected at the borders), I the intensity in [0, 1]
        the normalized input x [N, 1, H, W] stands for; x itself when highpass_sigma is 0. `role` picks
        the blur matrices of that role's input size (any role, when all have x's size)."""
        if self.highpass_sigma <= 0:
            return x
        role = self._role_of(x, role, "log_highpass")
        mean, std = self.input_normalization
        L = torch.log(torch.relu(x * std + mean) + self.log_floor)  # relu: a clamp at 0 whose export keeps shapes
        blurred = getattr(self, f"blur_rows_{role}") @ L @ getattr(self, f"blur_cols_{role}")
        return L - blurred

    def local_contrast(self, h: torch.Tensor, role: str | None = None) -> torch.Tensor:
        """h / sqrt(G(h²) + 0.03²), G the Gaussian of contrast_sigma (reflected at the borders); h itself
        when contrast_sigma is 0."""
        if self.contrast_sigma <= 0:
            return h
        role = self._role_of(h, role, "local_contrast")
        energy = getattr(self, f"contrast_rows_{role}") @ (h * h) @ getattr(self, f"contrast_cols_{role}")
        return h / torch.sqrt(energy + CONTRAST_FLOOR * CONTRAST_FLOOR)

    def input_transform(self, x: torch.Tensor, role: str | None = None) -> torch.Tensor:
        """The fixed transform before the standardization: the log high-pass, then the local contrast
        normalization (each only where configured)."""
        return self.local_contrast(self.log_highpass(x, role), role)

    def standardize(self, role: str, x: torch.Tensor, R: torch.Tensor | None = None,
                    highpassed: bool = False) -> torch.Tensor:
        """x' = (h(x) − mean_R) / spread_R per pixel, h the input transform (or nothing; nothing either when
        x is `highpassed` already — transformed, as training augments it); R [N] (0 synthetic, 1 real),
        None: all real."""
        if not highpassed:
            x = self.input_transform(x, role)
        return standardize_by_modality(x, getattr(self, f"pixel_mean_{role}"), getattr(self, f"pixel_spread_{role}"), R)

    def encode_standardized(self, H: dict[str, torch.Tensor]):
        """(mu_y, log sigma_y) of already standardized images."""
        h = torch.cat([self.branches[r](H[r]) for r in ROLES], dim=1)
        return self.fc_mu(h), self.fc_log_sigma(h)

    def forward(self, mouth: torch.Tensor, eye_left: torch.Tensor, eye_right: torch.Tensor,
                R: torch.Tensor | None = None):
        """(mu_y, log sigma_y) of independent frames standardized by modality. A session-normalized encoder
        needs its session's frames in order: `encode_session`."""
        if self.session_normalization:
            raise ValueError("this encoder standardizes each frame with its session's statistics: "
                             "encode a session's frames in order with encode_session()")
        H = {"mouth": mouth, "eye_left": eye_left, "eye_right": eye_right}
        return self.encode_standardized({r: self.standardize(r, H[r], R) for r in ROLES})

    def encode_session(self, H: dict[str, torch.Tensor], R: torch.Tensor | None = None,
                       neutral: torch.Tensor | None = None):
        """(mu_y, log sigma_y) of one session's frames H (role -> [N, 1, H, W], in time order) as the
        runtime encodes them: with session normalization each frame standardized with the statistics of
        the frames up to it (`causal_session_standardize`; `neutral` [N]: the frames of a neutral hold, for
        an encoder with a session reference), otherwise by modality (R as in `forward`)."""
        if not self.session_normalization:
            return self(*(H[r] for r in ROLES), R=R)
        return self.encode_standardized(self.session_inputs(H, neutral))

    def session_inputs(self, H: dict[str, torch.Tensor],
                       neutral: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """One session's frames H (role -> [N, 1, H, W], in time order) as a session-normalized encoder's
        branches take them: transformed, then each standardized with the statistics of the frames up to it,
        the referenced cameras centred on the session's reference once `neutral` [N] has given one."""
        return {r: causal_session_standardize(self.input_transform(H[r], r), self.session_floor,
                                              neutral if r in self.session_reference else None,
                                              median=r in self.session_median) for r in ROLES}

    def config(self) -> dict:
        return {"input_sizes": {r: list(s) for r, s in self.input_sizes.items()}, "base_width": self.base_width,
                "latent_dim": self.latent_dim, "kernel_size": self.kernel_size, "highpass_sigma": self.highpass_sigma,
                "contrast_sigma": self.contrast_sigma, "input_normalization": list(self.input_normalization),
                "log_floor": self.log_floor, "session_normalization": self.session_normalization,
                "session_floor": self.session_floor,
                **({"session_reference": list(self.session_reference)} if self.session_reference else {}),
                **({"session_median": list(self.session_median)} if self.session_median else {})}
