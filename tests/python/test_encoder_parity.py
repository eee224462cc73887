# SPDX-License-Identifier: Apache-2.0
"""The C++ path (ONNX Runtime through hmdtrack.Encoder) against PyTorch and onnx's reference evaluator."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx_reference = pytest.importorskip("onnx.reference")

import hmdtrack  # noqa: E402
from hmdtrack_models import export  # noqa: E402
from hmdtrack_models.encoder import (  # noqa: E402
    ROLES,
    HeadsetEncoder,
    branch_channels,
    conv_output_side,
    reached_taps,
    without_padding_taps,
)


@pytest.fixture(scope="module")
def small_package(tmp_path_factory):
    torch.manual_seed(3)
    sizes = {"mouth": (48, 64), "eye_left": (32, 32), "eye_right": (32, 32)}
    encoder = HeadsetEncoder(sizes, base_width=4, kernel_size=3).eval()
    A = np.random.default_rng(0).normal(0, 0.1, (256, 256)).astype(np.float32)
    b = np.random.default_rng(1).normal(0, 0.1, 256).astype(np.float32)
    out = tmp_path_factory.mktemp("pkg") / "small"
    export.write_package(out, encoder, A, b, name="small", trained=False, description="test")
    return out, encoder, A, b


def test_encoder_matches_pytorch(small_package):
    path, encoder, _, _ = small_package
    cpp = hmdtrack.Encoder(hmdtrack.ModelPackage.load(str(path)), intra_op_threads=1)
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(5):
        x = {r: rng.uniform(-1, 1, (1, 1, *encoder.input_sizes[r])).astype(np.float32) for r in ROLES}
        mu, log_sigma = cpp.run(x["mouth"], x["eye_left"], x["eye_right"])
        with torch.no_grad():
            t_mu, t_ls = encoder(*(torch.from_numpy(x[r]) for r in ROLES))
        worst = max(worst, float(np.abs(mu - t_mu.numpy()[0]).max()), float(np.abs(log_sigma - t_ls.numpy()[0]).max()))
        assert float(np.abs(t_mu.numpy()).max()) > 1e-2  # outputs are not trivially near zero
    assert worst <= 1e-4


def test_encoder_matches_onnx_reference_evaluator(small_package):
    path, encoder, _, _ = small_package
    cpp = hmdtrack.Encoder(hmdtrack.ModelPackage.load(str(path)), intra_op_threads=1)
    ref = onnx_reference.ReferenceEvaluator(str(path / "encoder.onnx"))
    rng = np.random.default_rng(11)
    x = {r: rng.uniform(-1, 1, (1, 1, *encoder.input_sizes[r])).astype(np.float32) for r in ROLES}
    mu, _ = cpp.run(x["mouth"], x["eye_left"], x["eye_right"])
    (ref_mu,) = ref.run(["mu_y"], x)
    np.testing.assert_allclose(mu, ref_mu[0], atol=1e-4)


def test_wrong_input_size_is_refused(small_package):
    path, _, _, _ = small_package
    cpp = hmdtrack.Encoder(hmdtrack.ModelPackage.load(str(path)))
    with pytest.raises(hmdtrack.Error, match="input 'mouth' has 16 values"):
        cpp.run(np.zeros(16, np.float32), np.zeros((32, 32), np.float32), np.zeros((32, 32), np.float32))


def test_architecture_follows_the_paper():
    # Paper size: 3 x 256², base width 64, kernel 4: eight stride-2 convs, 64 channels doubling every
    # other layer, LeakyReLU(0.2) after each, no normalization layers, 1x1x512 per branch.
    e = HeadsetEncoder()
    for role in ROLES:
        convs = [m for m in e.branches[role].modules() if isinstance(m, torch.nn.Conv2d)]
        acts = [m for m in e.branches[role].modules() if isinstance(m, torch.nn.LeakyReLU)]
        assert len(convs) == 8 and len(acts) == 8
        assert [c.out_channels for c in convs] == [64, 64, 128, 128, 256, 256, 512, 512]
        assert all(c.stride == (2, 2) for c in convs)
        assert all(a.negative_slope == 0.2 for a in acts)
    assert not any(isinstance(m, (torch.nn.BatchNorm2d, torch.nn.InstanceNorm2d, torch.nn.GroupNorm,
                                  torch.nn.LayerNorm)) for m in e.modules())
    assert conv_output_side(256, 4) == 1
    assert branch_channels(8) == [8, 8, 16, 16, 32, 32, 64, 64]
    assert e.fc_mu.out_features == 256 and e.fc_log_sigma.out_features == 256
    with pytest.raises(ValueError, match="vanishes"):
        HeadsetEncoder({r: (64, 64) for r in ROLES}, kernel_size=4)


def test_the_exported_graph_cuts_the_kernel_taps_that_reach_only_padding(small_package):
    # Along one axis, by hand: a 3-tap stride-2 convolution padded by 1 reaches one sample with its centre
    # tap alone, two with the centre and the last, four with all three; the paper's 4-tap kernel reaches two
    # samples with its middle two.
    assert reached_taps(1, 3, 2, 1) == (1, 1) and reached_taps(2, 3, 2, 1) == (1, 2)
    assert reached_taps(4, 3, 2, 1) == (0, 2) and reached_taps(2, 4, 2, 1) == (1, 2)
    small = {"mouth": (48, 64), "eye_left": (32, 32), "eye_right": (32, 32)}
    for sizes, kernel, width, kernels in (
            ({r: (64, 64) for r in ROLES}, 3, 4, {r: [3, 3, 3, 3, 3, 2, 1, 1] for r in ROLES}),
            (small, 3, 4, {"mouth": [3, 3, 3, 3, 3, 2, 1, 1], "eye_left": [3, 3, 3, 3, 2, 1, 1, 1]}),
            ({r: (256, 256) for r in ROLES}, 4, 2, {r: [4] * 7 + [2] for r in ROLES})):
        torch.manual_seed(0)
        encoder = HeadsetEncoder(sizes, base_width=width, kernel_size=kernel).eval()
        cut = without_padding_taps(encoder)
        x = {r: torch.randn(3, 1, *sizes[r]) for r in ROLES}
        with torch.no_grad():
            for full, pruned in zip(encoder.encode_standardized(x), cut.encode_standardized(x)):
                torch.testing.assert_close(pruned, full, rtol=0, atol=1e-6)
        for role, want in kernels.items():
            convs = [m for m in cut.branches[role].modules() if isinstance(m, torch.nn.Conv2d)]
            assert [c.kernel_size[0] for c in convs] == want and all(c.stride == (2, 2) for c in convs)
        assert sum(p.numel() for p in cut.parameters()) < sum(p.numel() for p in encoder.parameters())
        # The encoder itself, which training goes on with, keeps its kernels.
        assert all(m.kernel_size == (kernel, kernel) for m in encoder.modules() if isinstance(m, torch.nn.Conv2d))
    # The package's graph is the cut one (and matches PyTorch's full encoder: the tests above).
    import onnx

    graph = onnx.load(str(small_package[0] / "encoder.onnx")).graph
    shapes = [next(list(a.ints) for a in n.attribute if a.name == "kernel_shape") for n in graph.node
              if n.op_type == "Conv"]
    assert len(shapes) == 24 and shapes.count([1, 1]) == 2 + 3 + 3 and shapes.count([2, 2]) == 3


def test_execution_provider_falls_back_to_cpu_and_says_why(default_model):
    p = hmdtrack.ModelPackage.load(str(default_model))
    cpu = hmdtrack.Encoder(p, intra_op_threads=1)
    assert cpu.provider == "cpu" and cpu.fallback_reason == ""
    cuda = hmdtrack.Encoder(p, intra_op_threads=1, provider="cuda")  # this machine's ONNX Runtime is a CPU build
    assert cuda.provider == "cpu"
    assert "CUDAExecutionProvider is not in this ONNX Runtime build" in cuda.fallback_reason
    x = [np.zeros((i["height"], i["width"]), np.float32) for i in p.inputs]
    np.testing.assert_array_equal(cuda.run(*x)[0], cpu.run(*x)[0])  # and runs the same
    with pytest.raises(hmdtrack.Error, match="unknown execution provider 'npu'"):
        hmdtrack.Encoder(p, provider="npu")


def test_time_runs_times_runs_on_the_bound_inputs(small_package):
    path, encoder, _, _ = small_package
    cpp = hmdtrack.Encoder(hmdtrack.ModelPackage.load(str(path)), intra_op_threads=1)
    x = {r: np.full((1, 1, *encoder.input_sizes[r]), 0.3, np.float32) for r in ROLES}
    cpp.run(x["mouth"], x["eye_left"], x["eye_right"])
    ms = cpp.time_runs(4)
    assert ms.shape == (4,) and (ms > 0).all()
    with pytest.raises(hmdtrack.Error, match="runs must be at least 1"):
        cpp.time_runs(0)


def test_the_fixed_input_transform_is_found_for_the_int8_encoder_to_keep_float(tmp_path):
    onnx = pytest.importorskip("onnx")
    sizes = {r: (32, 32) for r in ROLES}
    for contrast, matmuls in ((0.0, 6), (2.0, 12)):
        encoder = HeadsetEncoder(sizes, base_width=4, kernel_size=3, highpass_sigma=2.0,
                                 contrast_sigma=contrast).eval()
        export.export_onnx(encoder, tmp_path / "e.onnx")
        model = onnx.load(str(tmp_path / "e.onnx"))
        fixed = set(export.input_transform_nodes(model))
        by_name = {n.name: n for n in model.graph.node}
        ops = [by_name[n].op_type for n in fixed]
        # Per branch: the log, the blur (two matrix products), the local contrast's (two more, a square
        # root), the standardization.
        assert ops.count("Log") == 3 and ops.count("MatMul") == matmuls and ops.count("Div") >= 3, contrast
        assert ops.count("Sqrt") == (3 if contrast else 0) and "Conv" not in ops
        learned = [n for n in model.graph.node if n.op_type == "Conv" and n.name not in fixed]
        assert len(learned) == 3 * 8  # eight convolutions per branch, all of them quantized


def test_an_export_that_finishes_second_is_refused_and_leaves_the_first_package_whole(tmp_path, monkeypatch):
    """write_package builds in a folder of its own and renames it: another export finishing first into the same
    `out` keeps its package, and the later one is refused by name, its own folder gone."""
    torch.manual_seed(3)
    sizes = {r: (32, 32) for r in ROLES}
    encoder = HeadsetEncoder(sizes, base_width=4, kernel_size=3).eval()
    A, b = np.zeros((256, 256), np.float32), np.zeros(256, np.float32)
    out = tmp_path / "pkg"
    build, builds = export._write_package, []

    def first_finishes_meanwhile(folder, *args, **kwargs):
        build(folder, *args, **kwargs)
        builds.append(folder)
        if len(builds) == 1:  # the second export's package is built: the first one finishes now
            export.write_package(out, encoder, A, b, name="first", trained=False, description="the first")

    monkeypatch.setattr(export, "_write_package", first_finishes_meanwhile)
    with pytest.raises(FileExistsError, match=f"{out}: already exists; refusing to overwrite it"):
        export.write_package(out, encoder, A, b, name="second", trained=False, description="the second")
    monkeypatch.undo()
    assert len(builds) == 2 and builds[0] != builds[1]  # each export in a folder of its own
    assert hmdtrack.ModelPackage.load(str(out)).name == "first"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pkg"]  # neither build folder is left
    (tmp_path / "made").mkdir()
    assert out.stat().st_mode == (tmp_path / "made").stat().st_mode  # the package's folder as mkdir makes one
