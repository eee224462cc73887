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
