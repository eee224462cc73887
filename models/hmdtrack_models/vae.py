# SPDX-License-Identifier: Apache-2.0
"""The tracking VAE of §5.1: the decoder D(y, R), the linear map A_{y→z}, the loss of eq. 9 and the
augmentation. The encoder E is in encoder.py.

"The decoder network D is similar: three branches are created, with each branch consisting of a
fully-connected layer followed by eight stride-2 transposed convolutions with each layer followed by
a leaky ReLU with 0.2 leakiness. The first transposed convolution has 512 channels as input and this
value halves every other transposed convolution. We condition the decoder by concatenating the
conditioning variable R to every layer, replicating across all spatial dimensions for convolutional
layers." (paper §5.1)
"""

from __future__ import annotations

import functools
import math

import torch
import torch.nn.functional as F
from torch import nn

from .encoder import (
    CONV_LAYERS,
    LEAKINESS,
    MODALITIES,
    ROLES,
    HeadsetEncoder,
    blur_matrix,
    gaussian_taps,
    set_modality_statistics,
    standardize_by_modality,
)

# eq. 9: λ_H ‖H − Ĥ‖² + λ_A ‖z − A y‖² + λ_Y KL
LAMBDA_H, LAMBDA_A, LAMBDA_Y = 1.0, 0.1, 0.1
# The augmentation's default ranges: shift as a fraction of the side, scale 1 ± this, degrees, gain 1 ± this.
AUGMENT_SHIFT, AUGMENT_SCALE, AUGMENT_ROTATION_DEG, AUGMENT_GAIN = 0.05, 0.1, 10.0, 0.15


def decoder_channels(base_width: int, layers: int = CONV_LAYERS) -> list[int]:
    """Input channels of each transposed convolution (before R is appended): base, base, base/2, ..."""
    return [max(1, base_width // 2 ** (i // 2)) for i in range(layers)]


class DecoderBranch(nn.Module):
    """FC(y ⊕ R) then eight transposed convolutions, R appended to every layer's input.

    The paper's 256×256 images take eight doublings from the FC's 1×1 map, so all eight are stride 2.
    A smaller image needs fewer doublings: the last ⌊log2(side)⌋ layers have stride 2 and the first
    ones stride 1 (kernel 3, size-preserving), so that the branch works at its image's own size
    instead of rendering 256×256 and throwing most of it away. A side that is not a power of two is
    area-averaged down from the next one. Every layer but the last is followed by LeakyReLU(0.2);
    the last gives the image itself (normalized intensities, unbounded), so it is linear.

    `start_side` > 1 makes the FC's output a map of about that side instead of the paper's 1×1 (so
    ⌊log2(side / start_side)⌋ doublings): the FC then places each part of the image itself, where from
    1×1 every pixel has to come out of the same base_width numbers through the transposed
    convolutions — with a narrow decoder too few to draw a frame (models/README.md, session 9).
    """

    def __init__(self, height: int, width: int, latent_dim: int, base_width: int, kernel_size: int,
                 start_side: int = 1):
        super().__init__()
        if start_side < 1 or start_side > min(height, width):
            raise ValueError(f"decoder start side {start_side}: must be from 1 to the image's side "
                             f"({min(height, width)})")
        self.height, self.width = height, width
        doublings = min(CONV_LAYERS, max(0, int(math.floor(math.log2(min(height, width) / start_side)))))
        self.start = (math.ceil(height / 2 ** doublings), math.ceil(width / 2 ** doublings))
        channels = decoder_channels(base_width)
        self.fc = nn.Linear(latent_dim + 1, channels[0] * self.start[0] * self.start[1])
        padding, output_padding = (kernel_size - 1) // 2, kernel_size % 2  # out = 2 · in for k = 3 or 4
        outs = [*channels[1:], 1]
        convs = []
        for i, (c_in, c_out) in enumerate(zip(channels, outs)):
            if i < CONV_LAYERS - doublings:
                convs.append(nn.ConvTranspose2d(c_in + 1, c_out, 3, stride=1, padding=1))
            else:
                convs.append(nn.ConvTranspose2d(c_in + 1, c_out, kernel_size, stride=2, padding=padding,
                                                output_padding=output_padding))
        self.convs = nn.ModuleList(convs)
        self.channels0 = channels[0]

    def forward(self, y: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
        r = R.view(-1, 1).to(y.dtype)
        x = F.leaky_relu(self.fc(torch.cat([y, r], dim=1)), LEAKINESS)
        x = x.view(-1, self.channels0, *self.start)
        for i, conv in enumerate(self.convs):
            plane = r.view(-1, 1, 1, 1).expand(-1, 1, x.shape[2], x.shape[3])
            x = conv(torch.cat([x, plane], dim=1))
            if i < len(self.convs) - 1:
                x = F.leaky_relu(x, LEAKINESS)
        if x.shape[2:] != (self.height, self.width):
            x = F.adaptive_avg_pool2d(x, (self.height, self.width))
        return x


class HeadsetDecoder(nn.Module):
    """D(y, R) → (Ĥ^m, Ĥ^l, Ĥ^r); R = 1 for real headset frames, 0 for synthetic ones."""

    def __init__(self, output_sizes: dict[str, tuple[int, int]], latent_dim: int = 256, base_width: int = 512,
                 kernel_size: int = 4, start_side: int = 1):
        super().__init__()
        self.branches = nn.ModuleDict(
            {role: DecoderBranch(*output_sizes[role], latent_dim, base_width, kernel_size, start_side)
             for role in ROLES}
        )

    def forward(self, y: torch.Tensor, R: torch.Tensor) -> dict[str, torch.Tensor]:
        return {role: branch(y, R) for role, branch in self.branches.items()}


class TrackingVAE(nn.Module):
    """E, D and A_{y→z} trained together (eq. 9).

    A works on standardized z: ẑ = z_mean + z_scale ⊙ (W y + c), with z_mean and z_scale the
    synthetic training frames' per-dimension mean and standard deviation (buffers, set by training).
    The paper's z is the code of a VAE with a unit Gaussian prior, so roughly unit-variance per
    dimension; standardizing gives any z that scale, so that λ_A = 0.1 weighs it as the paper does.
    `regressor()` folds the scaling into the package's (A, b). The encoder standardizes each image
    per pixel with its modality's statistics (HeadsetEncoder.standardize); D reconstructs the
    standardized images (`out["H"]`), the target of eq. 9's image term.

    With `target_pool` F > 1, D reconstructs the standardized target averaged over F×F blocks (D built
    for the images' sides / F): the real camera's white noise, which the log amplifies where the frame
    is dark, averages out, where the face's edges survive. eq. 9's image term stays a sum over the
    image's pixels — each block's squared error counts F² times (`out["pixel_area"]`), as the error
    of D's output enlarged to the full image against the block-averaged target.
    """

    def __init__(self, encoder: HeadsetEncoder, decoder: HeadsetDecoder, z_dim: int = 256,
                 separate_targets: bool = False, target_pool: int = 1):
        super().__init__()
        for role, size in encoder.input_sizes.items():
            if target_pool < 1 or any(side % target_pool for side in size):
                raise ValueError(f"target pool {target_pool}: must be a positive divisor of the {role} image's "
                                 f"sides {size}")
        self.encoder, self.decoder = encoder, decoder
        self.target_pool = target_pool
        self.A = nn.Linear(encoder.latent_dim, z_dim)
        self.register_buffer("z_mean", torch.zeros(z_dim))
        self.register_buffer("z_scale", torch.ones(z_dim))
        # `separate_targets`: D's targets are not the encoder's inputs (training's `decoder_target` and
        # `decoder_blur`) and have per-pixel statistics of their own.
        for role in ROLES if separate_targets else ():
            shape = (len(MODALITIES), 1, *encoder.input_sizes[role])
            self.register_buffer(f"target_mean_{role}", torch.zeros(shape))
            self.register_buffer(f"target_spread_{role}", torch.ones(shape))

    def set_target_statistics(self, role: str, modality: str, mean, spread) -> None:
        set_modality_statistics(self, "target", role, modality, mean, spread)

    def standardize_target(self, role: str, x: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
        mean, spread = getattr(self, f"target_mean_{role}"), getattr(self, f"target_spread_{role}")
        return standardize_by_modality(x, mean, spread, R)

    def target_statistics(self, role: str, modality_index: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, spread) [1, h, w] that standardized D's target of one role and modality (0 synthetic,
        1 real), at D's resolution (block-averaged with `target_pool`): for showing D's output as images."""
        prefix, owner = ("target", self) if hasattr(self, f"target_mean_{role}") else ("pixel", self.encoder)
        stats = [getattr(owner, f"{prefix}_{what}_{role}")[modality_index] for what in ("mean", "spread")]
        if self.target_pool > 1:
            stats = [F.avg_pool2d(x, self.target_pool) for x in stats]
        return stats[0], stats[1]

    def regress(self, y: torch.Tensor) -> torch.Tensor:
        return self.z_mean + self.z_scale * self.A(y)

    def regressor(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(A, b) of z = A y + b in z's own units."""
        return self.z_scale[:, None] * self.A.weight, self.z_mean + self.z_scale * self.A.bias

    def forward(self, H: dict[str, torch.Tensor], R: torch.Tensor, sample: bool = True,
                generator: torch.Generator | None = None, decode: bool = True, highpassed: bool = False,
                targets: dict[str, torch.Tensor] | None = None):
        """`generator` draws the reparameterization noise (training passes its per-step generator, so a
        resumed run draws what the uninterrupted one would have); `decode=False` skips D (the
        synthetic-only baseline has no decoder term); `highpassed`: H is log high-passed already;
        `targets`: what D is to reconstruct, if not H (standardized with the target statistics into
        `out["H"]`)."""
        H_std = {r: self.encoder.standardize(r, H[r], R, highpassed) for r in ROLES}
        target = H_std if targets is None else {r: self.standardize_target(r, targets[r], R) for r in ROLES}
        if self.target_pool > 1:
            target = {r: F.avg_pool2d(t, self.target_pool) for r, t in target.items()}
        mu, log_sigma = self.encoder.encode_standardized(H_std)
        if sample:  # reparameterization: y = mu + sigma * eps
            eps = torch.randn(mu.shape, generator=generator, dtype=mu.dtype).to(mu.device)
            y = mu + torch.exp(log_sigma) * eps
        else:
            y = mu
        H_hat = self.decoder(y, R) if decode else None
        return {"H_hat": H_hat, "H": target, "mu": mu, "log_sigma": log_sigma, "y": y, "z_hat": self.regress(y),
                "z_scale": self.z_scale, "pixel_area": self.target_pool ** 2}


def loss_eq9(H: dict[str, torch.Tensor], out: dict, z: torch.Tensor, synthetic: torch.Tensor,
             lambdas: tuple[float, float, float] = (LAMBDA_H, LAMBDA_A, LAMBDA_Y)):
    """λ_H ‖H − Ĥ‖² + λ_A ‖z − A y‖² + λ_Y KL(N(mu, σ) ‖ N(0, I)), λ = (1, 0.1, 0.1) (paper §5.1).

    Each term is what the paper writes, a squared norm (or the KL) of one headset frame: a sum over
    its pixels (all three images), over z's dimensions, over y's dimensions; then averaged over the
    frames of the batch. Summing is what makes λ_Y mean something: averaging the image term over
    pixels instead would weigh each pixel thousands of times less against the KL, and y collapses
    to the prior. z − A y is measured in standardized z (`out["z_scale"]`, see TrackingVAE). The A term
    uses synthetic frames only — z is known only for them — and real frames' z may be NaN.
    Returns (total, {"H": ..., "A": ..., "KL": ...}).
    """
    n = z.shape[0]
    recon = out.get("pixel_area", 1) * sum(((out["H_hat"][r] - H[r]) ** 2).sum() for r in ROLES) / n
    mask = synthetic.bool().view(-1, 1)
    # Real frames' z is unknown (NaN): replace it before subtracting, since a NaN in the branch that
    # torch.where drops still poisons the gradient.
    z_known = torch.where(mask, z, out["z_hat"].detach())
    scale = out.get("z_scale")
    err = (z_known - out["z_hat"]) if scale is None else (z_known - out["z_hat"]) / scale
    sq = torch.where(mask, err ** 2, torch.zeros_like(err))
    a_term = sq.sum() / mask.sum().clamp(min=1)
    mu, log_sigma = out["mu"], out["log_sigma"]
    kl = (0.5 * (mu ** 2 + torch.exp(2 * log_sigma) - 1 - 2 * log_sigma)).sum() / n
    l_h, l_a, l_y = lambdas
    total = l_h * recon + l_a * a_term + l_y * kl
    return total, {"H": recon.detach(), "A": a_term.detach(), "KL": kl.detach()}


def augment(x: torch.Tensor, generator: torch.Generator, *, mean: float = 0.5, std: float = 0.5,
            max_shift: float = AUGMENT_SHIFT, max_scale: float = AUGMENT_SCALE,
            max_rotation_deg: float = AUGMENT_ROTATION_DEG, max_gain: float = AUGMENT_GAIN, highpassed: bool = False,
            max_blur: float = 0.0) -> torch.Tensor:
    """The paper's augmentation: "a random translation, scaling, and rotation crop on the images" and a
    random scaling of "the intensity values". x: [N, C, H, W] normalized as x = (p − mean) / std; each
    image gets its own affine map (shift as a fraction of the side) and gain on p, the same for its C
    channels; outside the image, p = 0. `highpassed`: x is log high-passed (HeadsetEncoder.log_highpass),
    where a gain on p is nothing (the high-pass takes it out): the gain scales x itself — the
    log-contrast, which differs between the IR and the visible albedo — and outside the image x = 0,
    no edge. `max_blur` > 0: then
    a Gaussian blur of σ drawn uniformly in [0, max_blur] input pixels per image (how sharp a camera
    sees skin varies: IR light scatters under it, a near-field lens defocuses as the headset moves;
    models/README.md); the random draws are the same as without it up to there."""
    n = x.shape[0]
    u = lambda: 2 * torch.rand(n, generator=generator) - 1  # noqa: E731  uniform in [-1, 1]
    angle = torch.deg2rad(max_rotation_deg * u())
    scale = 1 + max_scale * u()
    tx, ty = 2 * max_shift * u(), 2 * max_shift * u()  # affine_grid works in [-1, 1] coordinates
    cos, sin = torch.cos(angle) / scale, torch.sin(angle) / scale
    theta = torch.stack([torch.stack([cos, -sin, tx], 1), torch.stack([sin, cos, ty], 1)], 1).to(x.dtype)
    grid = F.affine_grid(theta, list(x.shape), align_corners=False)
    gain = (1 + max_gain * u()).to(x.dtype).view(-1, 1, 1, 1)
    if highpassed:
        out = gain * F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        return random_blur(out, max_blur, generator) if max_blur > 0 else out
    background = -mean / std  # p = 0 outside the image
    warped = F.grid_sample(x - background, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    if max_blur > 0:
        warped = random_blur(warped, max_blur, generator)  # p = 0 beyond the border: no new edge
    warped = warped + background
    return (gain * (warped * std + mean) - mean) / std


def illumination(x: torch.Tensor, max_log: float, generator: torch.Generator, *, mean: float = 0.5,
                 std: float = 0.5) -> torch.Tensor:
    """x [N, C, H, W] (normalized, x = (p − mean) / std) lit anew: p times exp(f), f a random smooth field
    per image (the same for its C channels), clipped to [0, 1] as a sensor saturates. f is a quadratic
    in the image's coordinates u, v ∈ [−1, 1]: max_log · (c0 + c1 u + c2 v + c3 u² + c4 v² + c5 u v),
    c ~ U(−1, 1) — an exposure, a falloff across the image and a hot spot or vignette wherever its
    extremum falls. A headset's near-field LEDs and wide lenses light a face with such fields (inverse-
    square falloff with depth, the beam, cos⁴ vignetting), the capture rig's distant lights hardly at
    all; the log high-pass takes a smooth field out only where the image is bright (log(p e^f + floor)
    is not log p + f near the floor) and not at its borders. Rendered without the vignetting or without
    the falloff alone, the synthetic-only baseline's r2 on the issue's real recording went from −4.0
    to −1.8; trained with max_log = 1, its mean r2 on five real recordings went from −5.9 to −1.8, the
    tracking VAE's (which standardizes real frames with their own statistics) did not change
    (models/README.md, session 8)."""
    n, _, h, w = x.shape
    c = max_log * (2 * torch.rand(n, 6, generator=generator) - 1).to(x.dtype)
    v, u = torch.meshgrid(torch.linspace(-1, 1, h, dtype=x.dtype), torch.linspace(-1, 1, w, dtype=x.dtype),
                          indexing="ij")
    basis = torch.stack([torch.ones_like(u), u, v, u * u, v * v, u * v])  # [6, H, W]
    field = torch.einsum("nk,khw->nhw", c, basis)[:, None]
    p = torch.clamp(x * std + mean, 0.0, 1.0)
    return (torch.clamp(p * torch.exp(field), 0.0, 1.0) - mean) / std


def input_noise(x: torch.Tensor, max_std: float, generator: torch.Generator, min_std: float = 0.0) -> torch.Tensor:
    """x [N, C, H, W] (standardized encoder inputs) plus white Gaussian noise of standard deviation k ~
    U(min_std, max_std) per image. The headset camera's noise is white and new in every frame, and the log
    high-pass raises it wherever a real frame is dark: standardized, a real image carries it everywhere,
    a render none. Trained so, the encoder reads the face through it (models/README.md, session 11)."""
    k = min_std + (max_std - min_std) * torch.rand(x.shape[0], 1, 1, 1, generator=generator).to(x)
    return x + k * torch.randn(x.shape, generator=generator).to(x)


# The headset sensor's noise in intensity units (p in [0, 1] of 255 DN): shot noise of variance
# 0.6 DN per DN of signal and a read noise of 2.5 DN (docs/simulator.md; for a real camera, what its
# photon-transfer measurement gives).
SENSOR_SHOT_GAIN, SENSOR_READ_NOISE = 0.6 / 255, 2.5 / 255


def sensor_noise(x: torch.Tensor, max_k: float, generator: torch.Generator, *, mean: float = 0.5,
                 std: float = 0.5) -> torch.Tensor:
    """x [N, C, H, W] (normalized, x = (p − mean) / std) with the headset sensor's noise added on p:
    variance k (0.6/255 · p + (2.5/255)²), k ~ U(0, max_k) per image — max_k = 1 adds up to the noise
    a real frame has already. The encoder is to read the face, not the noise: trained without it, the
    sensor's own noise level moved mu_y on real frames by 0.95 of its spread across frames, trained
    with it (max_k = 1) by 0.68 (models/README.md, session 7: r2 did not change)."""
    p = torch.clamp(x * std + mean, 0.0, 1.0)
    k = max_k * torch.rand(x.shape[0], generator=generator).to(x.dtype).view(-1, 1, 1, 1)
    sd = torch.sqrt(k * (SENSOR_SHOT_GAIN * p + SENSOR_READ_NOISE ** 2))
    noisy = torch.clamp(p + sd * torch.randn(x.shape, generator=generator, dtype=x.dtype), 0.0, 1.0)
    return (noisy - mean) / std


@functools.lru_cache(maxsize=16)
def _blur_matrices(height: int, width: int, sigma: float) -> tuple[torch.Tensor, torch.Tensor]:
    taps = gaussian_taps(sigma)
    return torch.from_numpy(blur_matrix(height, taps)), torch.from_numpy(blur_matrix(width, taps).T.copy())


def gaussian_blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """x [N, C, H, W] blurred by a Gaussian of `sigma` pixels (radius ⌈3 sigma⌉, mirrored at the borders
    without repeating the edge: OpenCV's BORDER_REFLECT_101) — the encoder's blur (encoder.blur_matrix),
    as two matrix products."""
    rows, cols = _blur_matrices(x.shape[-2], x.shape[-1], float(sigma))
    return rows.to(x.dtype) @ x @ cols.to(x.dtype)


def random_blur(x: torch.Tensor, max_sigma: float, generator: torch.Generator) -> torch.Tensor:
    """Each image of x [N, C, H, W] blurred by a Gaussian of its own σ ~ U(0, max_sigma) pixels, the same
    for its C channels (radius ⌈3 max_sigma⌉, zeros beyond the border; σ → 0 leaves it as it is)."""
    n, c = x.shape[:2]
    sigma = (max_sigma * torch.rand(n, generator=generator)).clamp_min(1e-3).to(x.dtype)
    r = max(1, math.ceil(3 * max_sigma))
    t = torch.arange(-r, r + 1, dtype=x.dtype)
    taps = torch.exp(-0.5 * (t[None, :] / sigma[:, None]) ** 2)
    taps = (taps / taps.sum(1, keepdim=True)).repeat_interleave(c, 0)  # [N·C, 2r + 1], one kernel per image
    rows = F.conv2d(x.reshape(1, n * c, *x.shape[2:]), taps.view(n * c, 1, 1, -1), padding=(0, r), groups=n * c)
    both = F.conv2d(rows, taps.view(n * c, 1, -1, 1), padding=(r, 0), groups=n * c)
    return both.reshape(x.shape)
