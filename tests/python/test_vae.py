# SPDX-License-Identifier: Apache-2.0
"""The tracking VAE's pieces (§5.1): decoder architecture, loss eq. 9, augmentation, that it learns."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from hmdtrack_models.encoder import ROLES, HeadsetEncoder, pixel_statistics  # noqa: E402
from hmdtrack_models.vae import (  # noqa: E402
    HeadsetDecoder,
    TrackingVAE,
    augment,
    decoder_channels,
    gaussian_blur,
    illumination,
    loss_eq9,
    random_blur,
    sensor_noise,
)

SMALL = {"mouth": (32, 48), "eye_left": (32, 32), "eye_right": (32, 32)}


def small_vae(seed=0):
    torch.manual_seed(seed)
    enc = HeadsetEncoder(SMALL, base_width=4, kernel_size=3)
    dec = HeadsetDecoder(SMALL, base_width=16, kernel_size=4)
    return TrackingVAE(enc, dec)


def test_decoder_follows_the_paper():
    d = HeadsetDecoder({r: (256, 256) for r in ROLES})  # paper size
    for role in ROLES:
        b = d.branches[role]
        convs = [m for m in b.modules() if isinstance(m, torch.nn.ConvTranspose2d)]
        assert len(convs) == 8 and all(c.stride == (2, 2) for c in convs)
        # 512 input channels halving every other layer, + 1 for R on every layer.
        assert [c.in_channels for c in convs] == [513, 513, 257, 257, 129, 129, 65, 65]
        assert [c.out_channels for c in convs] == [512, 256, 256, 128, 128, 64, 64, 1]
        assert b.fc.in_features == 257  # y ⊕ R
    assert not any(isinstance(m, (torch.nn.BatchNorm2d, torch.nn.InstanceNorm2d, torch.nn.GroupNorm,
                                  torch.nn.LayerNorm)) for m in d.modules())
    assert decoder_channels(16) == [16, 16, 8, 8, 4, 4, 2, 2]
    # A 64×64 image needs six doublings from 1×1: the first two layers keep the size.
    small = HeadsetDecoder({r: (64, 64) for r in ROLES}, base_width=16).branches["mouth"]
    assert [c.stride for c in small.convs] == [(1, 1)] * 2 + [(2, 2)] * 6 and small.start == (1, 1)
    with torch.no_grad():
        out = HeadsetDecoder(SMALL, base_width=8)(torch.zeros(2, 256), torch.tensor([0.0, 1.0]))
    assert {r: tuple(v.shape) for r, v in out.items()} == {r: (2, 1, *SMALL[r]) for r in ROLES}


def test_decoder_start_side_makes_the_fc_draw_a_map():
    # From an 8×8 map a 64×64 image is three doublings: five size-keeping layers, then three stride 2.
    d = HeadsetDecoder({r: (64, 64) for r in ROLES}, base_width=16, start_side=8)
    b = d.branches["mouth"]
    assert b.start == (8, 8) and b.fc.out_features == 16 * 8 * 8
    assert [c.stride for c in b.convs] == [(1, 1)] * 5 + [(2, 2)] * 3
    assert [c.in_channels for c in b.convs] == [17, 17, 9, 9, 5, 5, 3, 3]  # the paper's channels, + R
    # A side that is not a power of two: the map rounds up and the output is area-averaged to the size.
    with torch.no_grad():
        out = HeadsetDecoder(SMALL, base_width=8, start_side=4)(torch.zeros(2, 256), torch.tensor([0.0, 1.0]))
    assert {r: tuple(v.shape) for r, v in out.items()} == {r: (2, 1, *SMALL[r]) for r in ROLES}
    assert HeadsetDecoder(SMALL, base_width=8, start_side=4).branches["mouth"].start == (4, 6)
    for bad in (0, 33):
        with pytest.raises(ValueError, match=f"decoder start side {bad}: must be from 1 to the image's side \\(32\\)"):
            HeadsetDecoder(SMALL, base_width=8, start_side=bad)


def test_target_pool_reconstructs_block_means_weighted_per_pixel():
    torch.manual_seed(0)
    enc = HeadsetEncoder(SMALL, base_width=4, kernel_size=3)
    dec = HeadsetDecoder({r: (h // 4, w // 4) for r, (h, w) in SMALL.items()}, base_width=8)
    vae = TrackingVAE(enc, dec, target_pool=4)
    H = {r: torch.randn(2, 1, *SMALL[r]) for r in ROLES}
    R = torch.tensor([0.0, 1.0])
    with torch.no_grad():
        out = vae(H, R, sample=False)
    for r, (h, w) in SMALL.items():
        full = enc.standardize(r, H[r], R).numpy()  # the encoder's input, D's target before pooling
        blocks = full.reshape(2, 1, h // 4, 4, w // 4, 4).mean(axis=(3, 5))
        np.testing.assert_allclose(out["H"][r].numpy(), blocks, rtol=1e-5, atol=1e-6)
        assert out["H_hat"][r].shape == (2, 1, h // 4, w // 4)
    # The image term is the per-pixel sum of the full image: each block's squared error counts 16 times.
    zeros = {**out, "H_hat": {r: torch.zeros_like(v) for r, v in out["H"].items()}}
    _, parts = loss_eq9(out["H"], zeros, torch.zeros(2, 256), synthetic=torch.zeros(2))
    expected = 16 * sum(float((out["H"][r] ** 2).sum()) for r in ROLES) / 2
    assert parts["H"].item() == pytest.approx(expected, rel=1e-5)
    with pytest.raises(ValueError, match=r"target pool 3: must be a positive divisor of the mouth image's sides"):
        TrackingVAE(enc, dec, target_pool=3)


def test_decoder_is_conditioned_on_R():
    torch.manual_seed(0)
    d = HeadsetDecoder(SMALL, base_width=8)
    y = torch.randn(1, 256)
    with torch.no_grad():
        real, syn = d(y, torch.ones(1)), d(y, torch.zeros(1))
    assert not torch.allclose(real["mouth"], syn["mouth"])


def test_loss_against_hand_computed_values():
    H = {r: torch.zeros(2, 1, 1, 2) for r in ROLES}
    H_hat = {r: torch.ones(2, 1, 1, 2) * (i + 1) for i, r in enumerate(ROLES)}  # errors 1, 2, 3
    mu = torch.tensor([[1.0, 0.0], [0.0, 0.0]])
    log_sigma = torch.tensor([[0.0, np.log(2.0)], [0.0, 0.0]], dtype=torch.float32)
    z = torch.tensor([[1.0, 2.0, 3.0], [float("nan")] * 3])  # the second frame is real: z unknown
    z_hat = torch.tensor([[0.0, 2.0, 5.0], [9.0, 9.0, 9.0]])
    out = {"H_hat": H_hat, "mu": mu, "log_sigma": log_sigma, "z_hat": z_hat, "z_scale": torch.tensor([1.0, 2.0, 1.0])}
    total, parts = loss_eq9(H, out, z, synthetic=torch.tensor([1.0, 0.0]))
    recon = 2 * (1 + 4 + 9)  # per frame, the sum over both pixels of all three images; both frames alike
    a_term = 1 + 0 + 4  # the synthetic frame only, the sum over z's dimensions in units of z_scale
    # KL per dim: 0.5 (mu² + σ² − 1 − 2 log σ): [0.5, 0.5 (4 − 1 − 2 ln 2)], [0, 0]; summed, per frame
    kl = (0.5 + 0.5 * (3 - 2 * np.log(2.0))) / 2
    assert parts["H"].item() == pytest.approx(recon)
    assert parts["A"].item() == pytest.approx(a_term)
    assert parts["KL"].item() == pytest.approx(kl, rel=1e-6)
    assert total.item() == pytest.approx(1.0 * recon + 0.1 * a_term + 0.1 * kl, rel=1e-6)


def test_A_term_is_zero_on_real_frames():
    vae = small_vae()
    H = {r: torch.randn(3, 1, *SMALL[r]) for r in ROLES}
    out = vae(H, torch.ones(3))
    z = torch.full((3, 256), float("nan"))  # no z for real frames
    total, parts = loss_eq9(H, out, z, synthetic=torch.zeros(3))
    assert parts["A"].item() == 0.0 and torch.isfinite(total)
    total.backward()
    assert vae.A.weight.grad is None or float(vae.A.weight.grad.abs().sum()) == 0.0


def test_a_few_steps_lower_the_loss():
    vae = small_vae(1)
    g = torch.Generator().manual_seed(0)
    # Images with structure to learn: smooth ramps whose direction and contrast vary by frame.
    yy, xx = torch.meshgrid(torch.linspace(-1, 1, 32), torch.linspace(-1, 1, 48), indexing="ij")
    a, b = torch.rand(8, 1, 1, 1, generator=g), torch.rand(8, 1, 1, 1, generator=g)
    ramp = a * xx + b * yy
    H = {"mouth": ramp, "eye_left": ramp[..., :32], "eye_right": -ramp[..., 16:]}
    z = torch.randn(8, 256, generator=g)
    R = torch.tensor([0.0, 1.0] * 4)
    opt = torch.optim.Adam(vae.parameters(), lr=1e-3)
    losses, recon = [], []
    for _ in range(40):
        opt.zero_grad()
        total, parts = loss_eq9(H, vae(H, R), z, synthetic=1 - R)
        total.backward()
        opt.step()
        losses.append(total.item())
        recon.append(parts["H"].item())
    # Measured: 0.30 -> 0.25 over 40 steps at this size; a broken gradient leaves it flat or rising.
    assert np.mean(losses[-5:]) < 0.9 * np.mean(losses[:5])
    assert np.mean(recon[-5:]) < 0.95 * np.mean(recon[:5])


def test_augmentation():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(4, 1, 24, 24, generator=g) * 2 - 1
    same = augment(x, g, max_shift=0, max_scale=0, max_rotation_deg=0, max_gain=0)
    torch.testing.assert_close(same, x, atol=1e-5, rtol=0)
    moved = augment(x, torch.Generator().manual_seed(1))
    assert moved.shape == x.shape and not torch.allclose(moved, x)
    # Gain alone scales the intensity p = x·std + mean.
    flat = torch.full((2, 1, 8, 8), 0.2)
    gained = augment(flat, torch.Generator().manual_seed(2), max_shift=0, max_scale=0, max_rotation_deg=0)
    p = gained * 0.5 + 0.5
    ratio = p / (0.2 * 0.5 + 0.5)
    assert torch.allclose(ratio, ratio[:, :, :1, :1].expand_as(ratio), atol=1e-5)
    assert float((ratio - 1).abs().max()) <= 0.15 + 1e-6
    # Log high-passed images: the gain scales x itself, and outside the image x = 0 (no edge).
    hp = torch.full((2, 1, 8, 8), 0.3)
    scaled = augment(hp, torch.Generator().manual_seed(2), max_shift=0, max_scale=0, max_rotation_deg=0,
                     highpassed=True)
    torch.testing.assert_close(scaled / 0.3, ratio, atol=1e-5, rtol=0)  # the same draws: the same gains
    shifted = augment(hp, torch.Generator().manual_seed(3), max_shift=0.3, max_gain=0, highpassed=True)
    assert float(shifted.min()) >= 0 and float(shifted.min()) < 0.05  # zero where the map left the image


def test_random_blur_matches_opencv_per_image_and_is_drawn_after_the_other_augmentations():
    cv2 = pytest.importorskip("cv2")
    g = torch.Generator().manual_seed(5)
    x = torch.rand(3, 1, 20, 24, generator=g) * 2 - 1
    sigmas = 1.5 * torch.rand(3, generator=torch.Generator().manual_seed(6))
    out = random_blur(x, 1.5, torch.Generator().manual_seed(6))
    r = 5  # ⌈3 · 1.5⌉
    for k in range(3):  # OpenCV's Gaussian of the same σ and size, zeros beyond the border
        ref = cv2.GaussianBlur(x[k, 0].numpy(), (2 * r + 1, 2 * r + 1), float(sigmas[k]),
                               borderType=cv2.BORDER_CONSTANT)
        np.testing.assert_allclose(out[k, 0].numpy(), ref, atol=1e-5)
    # In augment() the blur's σ are drawn after the five geometric and gain draws; off, nothing changes.
    hp = torch.rand(4, 1, 16, 16, generator=g)
    still = dict(max_shift=0, max_scale=0, max_rotation_deg=0, max_gain=0, highpassed=True)
    got = augment(hp, torch.Generator().manual_seed(7), max_blur=1.0, **still)
    g2 = torch.Generator().manual_seed(7)
    for _ in range(5):
        torch.rand(4, generator=g2)
    torch.testing.assert_close(got, random_blur(hp, 1.0, g2), atol=1e-5, rtol=0)
    torch.testing.assert_close(augment(hp, torch.Generator().manual_seed(7), **still), hp, atol=1e-5, rtol=0)
    # Not high-passed: p = 0 beyond the border, so a flat image darkens only at its edges.
    flat = torch.full((1, 1, 16, 16), 0.4)
    blurred = augment(flat, torch.Generator().manual_seed(8), max_blur=1.0, **{**still, "highpassed": False})
    torch.testing.assert_close(blurred[..., 6:10, 6:10], flat[..., 6:10, 6:10], atol=1e-5, rtol=0)
    assert float(blurred[0, 0, 0, 0]) < 0.4


def test_pixel_standardization_per_modality():
    x = np.array([[[[0.0, 1.0]]], [[[2.0, 1.0]]]], np.float32)  # two 1x2 images
    mean, spread = pixel_statistics(x, floor=0.5)
    np.testing.assert_allclose(mean, [[[1.0, 1.0]]])
    np.testing.assert_allclose(spread, [[[np.sqrt(1.25), 0.5]]])  # var 1 and 0, floor 0.5
    enc = HeadsetEncoder({r: (32, 32) for r in ROLES}, base_width=4, kernel_size=3)
    for k, modality in enumerate(("synthetic", "real")):
        for r in ROLES:
            enc.set_pixel_statistics(r, modality, np.full((1, 32, 32), k + 1.0, np.float32),
                                     np.full((1, 32, 32), 2.0 * (k + 1), np.float32))
    x = torch.full((2, 1, 32, 32), 5.0)
    R = torch.tensor([0.0, 1.0])
    out = enc.standardize("mouth", x, R)
    assert torch.allclose(out[0], torch.full((1, 32, 32), (5.0 - 1) / 2)) and torch.allclose(
        out[1], torch.full((1, 32, 32), (5.0 - 2) / 4))
    # Without R (the deployed encoder, and its ONNX export) frames are standardized as real.
    assert torch.allclose(enc.standardize("mouth", x), out[1:].expand(2, -1, -1, -1))
    H = {r: torch.randn(3, 1, 32, 32) for r in ROLES}
    mu_real, _ = enc(*(H[r] for r in ROLES))
    mu_r, _ = enc(*(H[r] for r in ROLES), R=torch.ones(3))
    mu_s, _ = enc(*(H[r] for r in ROLES), R=torch.zeros(3))
    assert torch.allclose(mu_real, mu_r) and not torch.allclose(mu_real, mu_s)


def test_log_highpass_against_opencv_and_what_it_takes_out():
    import cv2

    enc = HeadsetEncoder({r: (32, 32) for r in ROLES}, base_width=4, kernel_size=3, highpass_sigma=2.5)
    rng = np.random.default_rng(5)
    yy, xx = np.mgrid[0:32, 0:32] / 31.0
    reflectance = np.where((xx > 0.3) & (xx < 0.7) & (yy > 0.4), 0.2, 0.8) + 0.05 * rng.random((32, 32))
    x = (reflectance - 0.5) / 0.5  # normalized as the package says: mean 0.5, std 0.5
    with torch.no_grad():
        got = enc.log_highpass(torch.from_numpy(x.astype(np.float32))[None, None])[0, 0].numpy()
    # OpenCV: the same Gaussian (radius ceil(3 sigma)), mirrored at the border without repeating it.
    L = np.log(reflectance + 0.02)
    want = L - cv2.GaussianBlur(L, (2 * 8 + 1, 2 * 8 + 1), 2.5, borderType=cv2.BORDER_REFLECT_101)
    np.testing.assert_allclose(got, want, atol=1e-5)
    # A smooth illumination (a hot spot falling off to a fifth, and half the exposure) changes the
    # image by far more than it changes what the encoder sees.
    light = 0.5 * (0.2 + 0.8 * np.exp(-((xx - 0.5) ** 2 + (yy - 0.3) ** 2) / 0.3))
    lit = (reflectance * light - 0.5) / 0.5
    with torch.no_grad():
        got_lit = enc.log_highpass(torch.from_numpy(lit.astype(np.float32))[None, None])[0, 0].numpy()
    raw_change = np.linalg.norm(lit - x) / np.linalg.norm(x)  # 1.6
    seen_change = np.linalg.norm(got_lit - got) / np.linalg.norm(got)  # 0.22
    assert seen_change < raw_change / 5
    # Another log floor: log(I + 0.1), the config says so (a package rebuilds the same encoder).
    floored = HeadsetEncoder({r: (32, 32) for r in ROLES}, base_width=4, kernel_size=3, highpass_sigma=2.5,
                             log_floor=0.1)
    with torch.no_grad():
        got_floor = floored.log_highpass(torch.from_numpy(x.astype(np.float32))[None, None])[0, 0].numpy()
    L = np.log(reflectance + 0.1)
    want = L - cv2.GaussianBlur(L, (2 * 8 + 1, 2 * 8 + 1), 2.5, borderType=cv2.BORDER_REFLECT_101)
    np.testing.assert_allclose(got_floor, want, atol=1e-5)
    assert floored.config()["log_floor"] == 0.1 and HeadsetEncoder(**floored.config()).log_floor == 0.1
    with pytest.raises(ValueError, match="log_floor must be positive"):
        HeadsetEncoder({r: (32, 32) for r in ROLES}, base_width=4, kernel_size=3, highpass_sigma=2.5, log_floor=0)
    # Off, it is the identity; a blur wider than the input is refused.
    plain = HeadsetEncoder({r: (32, 32) for r in ROLES}, base_width=4, kernel_size=3)
    t = torch.from_numpy(x.astype(np.float32))[None, None]
    assert torch.equal(plain.log_highpass(t), t)
    with pytest.raises(ValueError, match="not smaller than the 32-pixel input"):
        HeadsetEncoder({r: (32, 32) for r in ROLES}, base_width=4, kernel_size=3, highpass_sigma=11)


def test_local_contrast_against_opencv_and_what_it_equalizes():
    import cv2

    enc = HeadsetEncoder({r: (32, 32) for r in ROLES}, base_width=4, kernel_size=3, highpass_sigma=2.0,
                         contrast_sigma=3.0)
    yy, xx = np.mgrid[0:32, 0:32] / 31.0
    inside = (xx > 0.3) & (xx < 0.7) & (yy > 0.4)  # a lip-like region: a strong albedo step, and a faint one

    def seen(step):
        x = (np.where(inside, 0.8 * step, 0.8) - 0.5) / 0.5
        with torch.no_grad():
            return enc.input_transform(torch.from_numpy(x.astype(np.float32))[None, None])[0, 0].numpy()

    strong, faint = seen(0.3), seen(0.85)
    # OpenCV: h / sqrt(G(h²) + 0.03²), both blurs mirrored at the border without repeating it.
    L = np.log(np.where(inside, 0.8 * 0.3, 0.8) + 0.02)
    h = L - cv2.GaussianBlur(L, (2 * 6 + 1, 2 * 6 + 1), 2.0, borderType=cv2.BORDER_REFLECT_101)
    want = h / np.sqrt(cv2.GaussianBlur(h * h, (2 * 9 + 1, 2 * 9 + 1), 3.0, borderType=cv2.BORDER_REFLECT_101)
                       + 0.03 ** 2)
    np.testing.assert_allclose(strong, want, atol=1e-4)
    # The same edge, with a step in log intensity 7.4 times smaller, is seen nearly alike (it is above the
    # floor): the high-pass alone keeps the factor 7.4.
    assert np.abs(faint).max() > 0.7 * np.abs(strong).max()
    assert np.corrcoef(faint.ravel(), strong.ravel())[0, 1] > 0.99
    hp = enc.log_highpass(torch.from_numpy(((np.where(inside, 0.8 * 0.85, 0.8) - 0.5) / 0.5)
                                           .astype(np.float32))[None, None])[0, 0].numpy()
    assert np.abs(hp).max() < np.abs(h).max() / 5
    # A flat image stays flat (the floor), and without a high-pass there is nothing to normalize.
    assert np.abs(seen(1.0)).max() < 1e-5
    with pytest.raises(ValueError, match="contrast_sigma needs highpass_sigma"):
        HeadsetEncoder({r: (32, 32) for r in ROLES}, base_width=4, kernel_size=3, contrast_sigma=3.0)


def test_sensor_noise_has_the_sensors_variance_scaled_per_image():
    # Flat images at two intensities: each image's noise variance over its pixels is k (0.6/255 p +
    # (2.5/255)^2) with k ~ U(0, 2): its mean over many images is the sensor's own variance.
    n, side = 400, 64
    for p in (0.05, 0.6):
        x = torch.full((n, 1, side, side), (p - 0.5) / 0.5)
        noisy = sensor_noise(x, 2.0, torch.Generator().manual_seed(int(p * 100)))
        per_image = ((noisy - x) * 0.5).var(dim=(1, 2, 3)) / (0.6 / 255 * p + (2.5 / 255) ** 2)
        assert float(per_image.mean()) == pytest.approx(1.0, rel=0.1)  # E[k] = 1; 400 draws: ±3 %
        # k spans [0, 2] (a variance over 4,096 pixels is within ±7 %, 3σ)
        assert float(per_image.min()) < 0.1 and 1.8 < float(per_image.max()) < 2.2
    # Intensities stay in [0, 1]; k = 0 leaves the image as it is.
    x = torch.full((4, 1, 8, 8), 1.0)
    assert float(sensor_noise(x, 2.0, torch.Generator().manual_seed(0)).max()) <= 1.0
    torch.testing.assert_close(sensor_noise(x, 0.0, torch.Generator().manual_seed(0)), x)


def test_illumination_multiplies_by_the_exponential_of_a_quadratic_field():
    # On a flat, dark image the log of the lit intensity over the unlit one is the field itself: a
    # quadratic in u, v ∈ [−1, 1] (least squares on the six monomials leaves nothing), the same for
    # an image's channels, its coefficients within ±max_log, and different from image to image.
    n, side = 64, 33
    p = 0.002  # dark enough that no field (|f| ≤ 6) reaches the clip at 1
    x = torch.full((n, 2, side, side), (p - 0.5) / 0.5, dtype=torch.float64)
    lit = illumination(x, 1.0, torch.Generator().manual_seed(3))
    field = torch.log((lit * 0.5 + 0.5) / p)
    torch.testing.assert_close(field[:, 0], field[:, 1])
    v, u = np.meshgrid(np.linspace(-1, 1, side), np.linspace(-1, 1, side), indexing="ij")
    basis = np.stack([np.ones_like(u), u, v, u * u, v * v, u * v], -1).reshape(-1, 6)
    coef, *_ = np.linalg.lstsq(basis, field[:, 0].reshape(n, -1).T.numpy(), rcond=None)
    residual = basis @ coef - field[:, 0].reshape(n, -1).T.numpy()
    assert np.abs(residual).max() < 1e-4
    assert np.abs(coef).max() <= 1.0 + 1e-4 and np.abs(coef).max() > 0.9  # 384 draws of U(−1, 1)
    assert coef.std(axis=1).min() > 0.4  # each coefficient varies between images
    # Clipped to [0, 1] like a saturating sensor; max_log = 0 leaves the image as it is.
    bright = torch.full((8, 1, 16, 16), 0.9)
    assert float(illumination(bright, 3.0, torch.Generator().manual_seed(0)).max()) <= 1.0
    torch.testing.assert_close(illumination(bright, 0.0, torch.Generator().manual_seed(0)), bright)


def test_gaussian_blur_matches_opencv_per_channel():
    import cv2

    x = np.random.default_rng(9).random((2, 2, 20, 30)).astype(np.float32)
    got = gaussian_blur(torch.from_numpy(x), 1.5).numpy()
    for n in range(2):
        for c in range(2):
            want = cv2.GaussianBlur(x[n, c], (11, 11), 1.5, borderType=cv2.BORDER_REFLECT_101)
            np.testing.assert_allclose(got[n, c], want, atol=1e-6)
