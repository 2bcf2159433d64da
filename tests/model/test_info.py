"""`payload info`: text and --json output, MACs and parameter bytes, one-line errors and exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tflite_builder import TensorSpec as TS
from tflite_builder import single_op_model

from payload.cli import main

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "models"
PAPER = FIXTURES / "unet_paper.tflite"
SMALL_BYTES = (FIXTURES / "unet_3stage.tflite").read_bytes()


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def conv_model(tmp_path) -> Path:
    """One CONV_2D, 8x8x4 -> 8x8x6, 3x3 SAME: 8*8*6 outputs x 3*3*4 taps = 13824 MACs."""
    w = np.arange(6 * 3 * 3 * 4).reshape(6, 3, 3, 4) % 7 - 3
    model = single_op_model(
        "CONV_2D",
        [
            TS("x", (1, 8, 8, 4), "int8", 0.5, -3),
            TS("w", (6, 3, 3, 4), "int8", [0.01] * 6, 0, data=w),
            TS("b", (6,), "int32", [0.005] * 6, 0, data=np.arange(6)),
        ],
        [TS("y", (1, 8, 8, 6), "int8", 0.25, 5)],
        {"padding": "SAME", "stride_w": 1, "stride_h": 1, "fused_activation_function": "RELU"},
        version=3,
    )
    path = tmp_path / "conv.tflite"
    path.write_bytes(model)
    return path


def test_text_report(capsys, conv_model):
    code, out, err = run(capsys, "info", str(conv_model))
    assert code == 0 and err == ""
    assert "  x  int8[1, 8, 8, 4]  scale 0.5 zp -3" in out
    assert "  y  int8[1, 8, 8, 6]  scale 0.25 zp 5" in out
    assert "CONV_2D v3  x1" in out
    assert "parameters: 240 bytes" in out  # 216 int8 weights + 6 int32 biases
    assert "MACs per frame: 13824 " in out
    assert "all 1 ops map to the Edge TPU" in out


def test_json_schema(capsys, conv_model):
    code, out, _ = run(capsys, "info", str(conv_model), "--json")
    assert code == 0
    d = json.loads(out)
    assert d["model"] == str(conv_model)
    assert d["inputs"] == [
        {"index": 0, "name": "x", "shape": [1, 8, 8, 4], "dtype": "int8", "scale": [0.5], "zero_point": [-3]}
    ]
    assert d["outputs"][0]["name"] == "y" and d["outputs"][0]["shape"] == [1, 8, 8, 6]
    assert d["operators"] == [{"opcode": "CONV_2D", "version": 3, "count": 1, "macs": 13824}]
    assert (d["num_operators"], d["parameter_bytes"], d["macs"]) == (1, 240, 13824)
    assert d["activation_peak_bytes"] == 8 * 8 * 4 + 8 * 8 * 6
    tpu = d["edgetpu"]
    assert set(tpu) >= {"ops", "cut_index", "mapped_ops", "cpu_ops", "parameter_bytes", "cache_bytes",
                        "fits_cache", "fully_mapped", "model_issues"}  # fmt: skip
    assert tpu["ops"][0] == {"index": 0, "opcode": "CONV_2D", "version": 3, "supported": True, "reason": "",
                             "on_tpu": True, "warnings": []}  # fmt: skip


def test_transpose_conv_macs(capsys, tmp_path):
    """Each of the 4x4 input pixels' 3 channels scatters a 3x3 patch into 5 output channels."""
    model = single_op_model(
        "TRANSPOSE_CONV",
        [
            TS("shape", (4,), "int32", data=np.array([1, 8, 8, 5])),
            TS("w", (5, 3, 3, 3), "int8", [0.01] * 5, 0, data=np.ones((5, 3, 3, 3))),
            TS("x", (1, 4, 4, 3), "int8", 0.5, 0),
        ],
        [TS("y", (1, 8, 8, 5), "int8", 0.25, 0)],
        {"padding": "SAME", "stride_w": 2, "stride_h": 2},
        version=3,
    )
    path = tmp_path / "tconv.tflite"
    path.write_bytes(model)
    code, out, _ = run(capsys, "info", str(path), "--json")
    assert code == 0
    assert json.loads(out)["macs"] == 16 * 3 * 9 * 5


def test_a_model_numpy_cannot_run_is_still_described(capsys, tmp_path):
    a, c = TS("a", (1, 4), "float32"), TS("c", (1, 4), "float32")
    b = TS("b", (1, 4), "float32", data=np.ones((1, 4)))
    path = tmp_path / "float.tflite"
    path.write_bytes(single_op_model("ADD", [a, b], [c]))
    code, out, _ = run(capsys, "info", str(path))
    assert code == 0
    assert "numpy backend: cannot run: op 0 ADD: input tensor 'a' is float32" in out
    assert "[cpu] op 0   ADD v1  tensor 'a' is float32; the Edge TPU runs 8-bit tensors only" in out


def _litert_macs(path: Path, per_op: bool = False):
    """MACs per frame counted from LiteRT's interpreter (op list and tensor shapes), not our reader:
    conv = output elements x KH x KW x Cin, transpose conv = input elements x KH x KW x Cout."""
    from collections import Counter

    from ai_edge_litert.interpreter import Interpreter

    it = Interpreter(model_path=str(path))
    shape = {t["index"]: tuple(int(d) for d in t["shape"]) for t in it.get_tensor_details()}
    macs: Counter[str] = Counter()
    for op in it._get_ops_details():
        name, ins, outs = op["op_name"], op["inputs"], op["outputs"]
        if name == "CONV_2D":
            _, kh, kw, cin = shape[ins[1]]
            macs[name] += int(np.prod(shape[outs[0]])) * kh * kw * cin
        elif name == "TRANSPOSE_CONV":
            cout, kh, kw, _ = shape[ins[1]]
            macs[name] += int(np.prod(shape[ins[2]])) * kh * kw * cout
        elif name in ("DEPTHWISE_CONV_2D", "FULLY_CONNECTED"):
            raise AssertionError(f"{name}: not in the paper U-Net; count it here before relying on this")
    return dict(macs) if per_op else sum(macs.values())


def test_paper_unet(capsys):
    code, out, _ = run(capsys, "info", str(PAPER), "--json")
    assert code == 0
    d = json.loads(out)
    assert d["inputs"][0]["shape"] == [1, 512, 512, 1] and d["inputs"][0]["dtype"] == "uint8"
    ops = {(o["opcode"], o["version"]): o["count"] for o in d["operators"]}
    assert sum(ops.values()) == d["num_operators"]
    assert {"CONV_2D", "TRANSPOSE_CONV", "PRELU", "MAX_POOL_2D", "CONCATENATION", "SOFTMAX",
            "QUANTIZE"} <= {k[0] for k in ops}  # fmt: skip
    assert d["macs"] == sum(o["macs"] for o in d["operators"])
    # exactly the count from LiteRT's own view of the same file (2.91 GMAC for this fixture's layout;
    # the paper quotes 3.6 GMAC for its own count)
    assert d["macs"] == _litert_macs(PAPER)
    assert {o["opcode"]: o["macs"] for o in d["operators"] if o["macs"]} == _litert_macs(PAPER, per_op=True)
    assert d["edgetpu"]["fits_cache"] and d["edgetpu"]["cut_index"] is not None


@pytest.mark.parametrize(
    "content",
    [
        pytest.param(lambda data: data[: len(data) // 2], id="truncated"),
        pytest.param(lambda data: b"TFL3" + bytes(range(256)) * 4, id="garbage"),
        pytest.param(lambda data: b"", id="empty"),
        pytest.param(lambda data: data[:4] + b"XXXX" + data[8:], id="wrong-magic"),
    ],
)
def test_bad_files_are_one_line_and_exit_2(capsys, tmp_path, content):
    bad = tmp_path / "bad.tflite"
    bad.write_bytes(content(PAPER.read_bytes()))
    code, out, err = run(capsys, "info", str(bad))
    assert code == 2 and out == ""
    assert err.startswith("payload info: error: ") and err.count("\n") == 1


def test_missing_file(capsys, tmp_path):
    code, _, err = run(capsys, "info", str(tmp_path / "nope.tflite"))
    assert code == 2 and err == f"payload info: error: model {tmp_path / 'nope.tflite'}: no such file\n"


def test_console_script_exit_code(tmp_path):
    bad = tmp_path / "bad.tflite"
    bad.write_bytes(b"\x00" * 100)
    out = subprocess.run([sys.executable, "-m", "payload", "info", str(bad)], capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.startswith("payload info: error: ") and "Traceback" not in out.stderr


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, 12287), st.integers(0, 255)), min_size=1, max_size=6))
def test_info_on_mutated_models_never_crashes(edits):
    """Bytes changed where the tables live (head and tail): described, or a one-line ModelError."""
    from payload.errors import PayloadError
    from payload.model.reader import load_model
    from payload.model.summary import format_text, summarize

    data = bytearray(SMALL_BYTES)
    for pos, value in edits:
        data[pos if pos < 4096 else len(data) - 1 - (pos - 4096)] = value
    try:
        summary = summarize(load_model(bytes(data), validate=False))
    except PayloadError:
        return
    assert format_text(summary) and json.dumps(summary.to_dict())


def test_bad_file_errors_name_the_file(capsys, tmp_path):
    """ "model file is empty" alone does not say which file; a folder is not "no such file"."""
    bad = tmp_path / "bad.tflite"
    bad.write_bytes(b"")
    code, _, err = run(capsys, "info", str(bad))
    assert code == 2 and err == f"payload info: error: model {bad}: model file is empty\n"
    bad.write_bytes(PAPER.read_bytes()[:5000])
    code, _, err = run(capsys, "info", str(bad))
    assert code == 2 and err.startswith(f"payload info: error: model {bad}: corrupt or truncated")
    code, _, err = run(capsys, "info", str(tmp_path))
    assert code == 2 and err == f"payload info: error: model {tmp_path}: is a folder, not a .tflite file\n"
