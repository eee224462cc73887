# SPDX-License-Identifier: Apache-2.0
"""The bundled default package and the package writer."""

from __future__ import annotations

import json

import hmdtrack
import numpy as np
import pytest
from conftest import copy_tree

PACKAGE_BUDGET_BYTES = 20 * 1024 * 1024


def test_default_package_loads_and_says_what_it_is(default_model):
    p = hmdtrack.ModelPackage.load(str(default_model))
    assert p.name == "default"
    assert p.trained is True and "tracking VAE" in p.description
    assert p.has_int8
    assert (p.y_dim, p.z_dim) == (256, 256)
    assert [i["role"] for i in p.inputs] == list(hmdtrack.ROLES)


def test_default_package_within_budget(default_model):
    assert sum(f.stat().st_size for f in default_model.iterdir()) <= PACKAGE_BUDGET_BYTES


def test_baseline_package_ships_beside_it_within_the_same_budget(default_model):
    baseline = default_model.parent / "baseline-synthetic-only"
    p = hmdtrack.ModelPackage.load(str(baseline))
    assert p.trained and "synthetic-only baseline" in p.description
    assert [i["role"] for i in p.inputs] == list(hmdtrack.ROLES)
    assert sum(f.stat().st_size for f in baseline.iterdir()) <= PACKAGE_BUDGET_BYTES


def test_replacing_the_regressor_changes_z_and_keeps_the_encoder(tmp_path, real_recording, default_model):
    model = copy_tree(default_model, tmp_path / "model")
    from hmdtrack_models import package

    A = np.eye(256, dtype=np.float32) * 2.0
    b = np.full(256, 0.5, np.float32)
    package.write_regressor(model, A, b)
    manifest = json.loads((model / "manifest.json").read_text())
    manifest["regressor"]["A"]["sha256"] = package.sha256(model / "regressor_A.npy")
    manifest["regressor"]["b"]["sha256"] = package.sha256(model / "regressor_b.npy")
    (model / "manifest.json").write_text(json.dumps(manifest))
    r = next(iter(hmdtrack.Tracker(str(real_recording), str(model))))
    np.testing.assert_allclose(r.z, 2.0 * r.y + 0.5, rtol=1e-6)


def test_unknown_format_version_is_refused(tmp_path, default_model):
    model = copy_tree(default_model, tmp_path / "model")
    manifest = json.loads((model / "manifest.json").read_text())
    manifest["format_version"] = 99
    (model / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(hmdtrack.Error, match="field 'format_version': this hmdtrack reads version 1"):
        hmdtrack.ModelPackage.load(str(model))


def test_graph_that_disagrees_with_the_manifest_is_refused(tmp_path, default_model):
    model = copy_tree(default_model, tmp_path / "model")
    manifest = json.loads((model / "manifest.json").read_text())
    manifest["inputs"][0]["width"] = 32
    (model / "manifest.json").write_text(json.dumps(manifest))
    want = r"graph input 'mouth' has shape \[-1, 1, 64, 64\], manifest.json says \[1, 1, 64, 32\]"
    with pytest.raises(hmdtrack.Error, match=want):
        hmdtrack.Encoder(hmdtrack.ModelPackage.load(str(model)))


def _package_with_graph(tmp_path, default_model, name, *, y_dim=256, mouth_type=None):
    """The default package without its session block, its encoder replaced by a small hand-built graph:
    mu_y = log_sigma_y = the mean of the three images, repeated y_dim times ([N, y_dim], N symbolic)."""
    import onnx
    from hmdtrack_models.package import file_entry
    from onnx import TensorProto, helper

    model = copy_tree(default_model, tmp_path / name)
    image = [helper.make_tensor_value_info(r, TensorProto.FLOAT, ["N", 1, 64, 64]) for r in hmdtrack.ROLES]
    nodes = []
    if mouth_type is not None:
        image[0] = helper.make_tensor_value_info("mouth", mouth_type, ["N", 1, 64, 64])
        nodes.append(helper.make_node("Cast", ["mouth"], ["mouth_f"], to=TensorProto.FLOAT))
    first = "mouth_f" if mouth_type is not None else "mouth"
    nodes += [
        helper.make_node("Concat", [first, "eye_left", "eye_right"], ["all"], axis=1),
        helper.make_node("Flatten", ["all"], ["flat"], axis=1),
        helper.make_node("ReduceMean", ["flat"], ["mean"], axes=[1], keepdims=1),
        helper.make_node("Tile", ["mean", "repeats"], ["mu_y"]),
        helper.make_node("Identity", ["mu_y"], ["log_sigma_y"]),
    ]
    repeats = helper.make_tensor("repeats", TensorProto.INT64, [2], [1, y_dim])
    outputs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, ["N", y_dim]) for n in ("mu_y", "log_sigma_y")]
    graph = helper.make_graph(nodes, "tiny", image, outputs, initializer=[repeats])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(model / "encoder.onnx"))
    manifest = json.loads((model / "manifest.json").read_text())
    manifest.pop("session")
    manifest["encoder"].update(file_entry(model, "encoder.onnx"))
    (model / "manifest.json").write_text(json.dumps(manifest))
    return hmdtrack.ModelPackage.load(str(model))


def test_graph_outputs_and_element_types_are_checked_against_the_manifest(tmp_path, default_model):
    # The control: a graph of the manifest's inputs and outputs, its batch axis symbolic, opens and runs.
    good = hmdtrack.Encoder(_package_with_graph(tmp_path, default_model, "good"))
    images = [np.full((64, 64), v, np.float32) for v in (0.1, 0.2, 0.6)]
    mu, log_sigma = good.run(*images)
    np.testing.assert_allclose(mu, np.full(256, 0.3), rtol=1e-5)
    np.testing.assert_allclose(log_sigma, mu)
    # mu_y of another size than the manifest's latent.y: refused when opened, not at the first run.
    narrow = _package_with_graph(tmp_path, default_model, "narrow", y_dim=128)
    want = r"graph output 'mu_y' has shape \[-1, 128\], manifest.json says \[1, 256\]"
    with pytest.raises(hmdtrack.Error, match=want):
        hmdtrack.Encoder(narrow)
    # An image input of another element type than float32.
    double = _package_with_graph(tmp_path, default_model, "double", mouth_type=11)  # TensorProto.DOUBLE
    with pytest.raises(hmdtrack.Error, match=r"graph input 'mouth' has element type float64, expected float32"):
        hmdtrack.Encoder(double)
