"""The committed fixture models (tests/fixtures/models) and the shipped model (models/).

No TensorFlow: LiteRT, payload's reader/emulator and the Edge TPU rules only. These are the
conversion checks of the issue, on the files the tools produced: uint8 I/O with int8 internals,
fixed batch-1 shapes, metadata consistent with the tensors, emulator == BUILTIN_REF exactly, and
the Edge TPU mapping (softmax heads cut at SOFTMAX; the logistic head maps entirely).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from payload.model.metadata import load_metadata
from tools.model.synthetic import structured_images

litert = pytest.importorskip("ai_edge_litert.interpreter")

REPO = Path(__file__).resolve().parents[2]
FIXTURES = REPO / "tests" / "fixtures" / "models"
SHIPPED = REPO / "models" / "landing_unet.tflite"
FIXTURE_STEMS = ["unet_paper", "unet_3stage", "unet_wide", "unet_logistic"]
ALL_MODELS = [FIXTURES / f"{s}.tflite" for s in FIXTURE_STEMS] + [SHIPPED]
SMALL = [FIXTURES / f"{s}.tflite" for s in ("unet_3stage", "unet_wide", "unet_logistic")]
REQUIRED_EXTRA = ("architecture", "tools", "command")


def _interp(path: Path):
    it = litert.Interpreter(
        model_path=str(path), experimental_op_resolver_type=litert.OpResolverType.BUILTIN_REF
    )
    it.allocate_tensors()
    return it


@pytest.mark.parametrize("path", ALL_MODELS, ids=lambda p: p.stem)
def test_file_exists_is_small_and_has_metadata(path):
    assert path.is_file(), f"{path} missing: run python -m tools.model.fixtures"
    assert path.stat().st_size < 1024 * 1024
    meta = load_metadata(path)
    assert path.with_suffix(".json").is_file()
    for key in REQUIRED_EXTRA:
        assert meta.extra.get(key), f"{path.name} metadata lacks extra.{key}"
    assert 0 < meta.theta_danger <= meta.theta_safe < 1
    assert meta.e1_kernel % 2 == 1 and meta.e2_history >= 1


@pytest.mark.parametrize("path", ALL_MODELS, ids=lambda p: p.stem)
def test_tensors_agree_with_metadata(path):
    meta = load_metadata(path)
    it = _interp(path)
    (inp,) = it.get_input_details()
    (out,) = it.get_output_details()
    assert list(inp["shape"]) == [1, meta.input_height, meta.input_width, meta.channels]
    assert list(inp["shape_signature"]) == list(inp["shape"])  # fixed shape, batch 1
    assert inp["dtype"] == np.uint8 and out["dtype"] == np.uint8
    assert list(out["shape"]) == [1, meta.input_height, meta.input_width, len(meta.classes)]
    # The uint8 input quantization is exactly the recorded normalization: raw pixels feed straight in.
    scale, zp = inp["quantization"]
    assert scale == pytest.approx(meta.input_scale, rel=1e-6)
    assert zp == round(-meta.input_offset / meta.input_scale)
    io = {inp["index"], out["index"]}
    op_outputs = {i for op in it._get_ops_details() for i in op["outputs"]}
    internal = [t for t in it.get_tensor_details() if t["index"] in op_outputs and t["index"] not in io]
    assert internal and all(t["dtype"] == np.int8 for t in internal)


@pytest.mark.parametrize("path", SMALL, ids=lambda p: p.stem)
def test_emulator_equals_builtin_ref(path):
    from tools.model.verify import emulator_vs_reference

    meta = load_metadata(path)
    images = structured_images(1, meta.input_height, meta.input_width, seed=11)
    check = emulator_vs_reference(path, images)
    assert check.elements == meta.input_height * meta.input_width * len(meta.classes)
    assert check.exact, f"{check.mismatches} of {check.elements} differ (max {check.max_abs_diff})"


@pytest.mark.slow
@pytest.mark.parametrize("path", [FIXTURES / "unet_paper.tflite", SHIPPED], ids=lambda p: p.stem)
def test_emulator_equals_builtin_ref_at_512(path):
    from tools.model.verify import emulator_vs_reference

    check = emulator_vs_reference(path, structured_images(1, 512, 512, seed=12))
    assert check.exact, f"{check.mismatches} of {check.elements} differ (max {check.max_abs_diff})"


@pytest.mark.parametrize("path", ALL_MODELS, ids=lambda p: p.stem)
def test_edgetpu_mapping(path):
    from tools.model.verify import edgetpu_summary

    meta = load_metadata(path)
    tpu = edgetpu_summary(path)
    assert tpu["model_issues"] == [] and tpu["fits_cache"]
    if len(meta.classes) == 1:
        assert tpu["fully_mapped"], tpu
    else:
        # A per-pixel softmax is not mappable: it and the output QUANTIZE run on the CPU.
        assert tpu["first_cpu_op"] == "SOFTMAX" and tpu["cpu_op_names"] == ["QUANTIZE", "SOFTMAX"], tpu
        assert tpu["cpu_ops"] == 2


def test_shipped_model_metadata_says_what_it_is():
    meta = load_metadata(SHIPPED)
    assert meta.name == "landing_unet" and meta.safe_class == "safe"
    if meta.extra.get("placeholder"):
        assert "UNTRAINED" in meta.extra["note"]
    else:
        for key in ("training", "training_data", "metrics", "checks"):
            assert meta.extra.get(key), f"shipped model metadata lacks extra.{key}"
        assert meta.extra["checks"]["emulator_vs_builtin_ref"]["exact"] is True
        assert meta.extra["metrics"]["test_accuracy"] is not None
