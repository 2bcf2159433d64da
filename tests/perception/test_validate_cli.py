"""`payload validate`: manifests, the V1/V2 sweep table, outputs, failing videos skipped."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from payload import cli
from payload.commands import validate
from payload.errors import InputError
from payload.model.metadata import ModelMetadata
from payload.perception.preprocess import gamma_table
from payload.perception.validation import (
    COMBOS,
    SWEEP,
    ManifestEntry,
    VideoResult,
    accuracy,
    load_manifest,
    v1_v2,
)


@pytest.fixture
def fake_model(monkeypatch, fake_backend):
    calls = []

    def open_model(cfg):
        b = fake_backend(64)
        calls.append(b)
        return (
            b,
            ModelMetadata(input_height=64, input_width=64, theta_safe=0.5, theta_danger=0.5),
            Path("fake"),
        )

    monkeypatch.setattr(validate, "open_model", open_model)
    return calls


def test_csv_manifest_with_header_comments_and_square(tmp_path):
    m = tmp_path / "m.csv"
    m.write_text(
        "# site survey\nvideo,label,square\nfield.mp4,safe\n\nsub/crack.mp4, unsafe ,0.2\nx.mp4,1,300\n"
    )
    entries = load_manifest(m)
    assert entries == [
        ManifestEntry(tmp_path / "field.mp4", True, None),
        ManifestEntry(tmp_path / "sub/crack.mp4", False, 0.2),
        ManifestEntry(tmp_path / "x.mp4", True, 300.0),
    ]


def test_toml_manifest(tmp_path):
    m = tmp_path / "m.toml"
    m.write_text(
        '[[video]]\npath = "a.mp4"\nlabel = "safe"\n\n'
        '[[video]]\npath = "b.mp4"\nlabel = "unsafe"\nsquare = 0.3\n'
    )
    assert load_manifest(m) == [
        ManifestEntry(tmp_path / "a.mp4", True),
        ManifestEntry(tmp_path / "b.mp4", False, 0.3),
    ]


@pytest.mark.parametrize(
    ("text", "needle"),
    [("a.mp4,maybe\n", "maybe"), ("a.mp4\n", "fields"), ("a.mp4,safe,big\n", "square"), ("", "no videos")],
)
def test_bad_csv_manifest(tmp_path, text, needle):
    m = tmp_path / "m.csv"
    m.write_text(text)
    with pytest.raises(InputError, match=needle):
        load_manifest(m)


def test_accuracy_and_v1_v2():
    def result(safe: bool, preds: dict[float, float]) -> VideoResult:
        sweep = {(c, t): preds[t] for c in COMBOS for t in SWEEP}
        return VideoResult(ManifestEntry(Path("v"), safe), 10, 0.0, sweep)

    # a safe video judged safe only at low θs; an unsafe one judged unsafe everywhere
    safe_video = result(True, {t: (1.0 if t <= 0.3 else 0.0) for t in SWEEP})
    unsafe_video = result(False, dict.fromkeys(SWEEP, 0.0))
    acc = accuracy([safe_video, unsafe_video])
    assert acc["raw"][0.1] == 1.0 and acc["raw"][0.5] == 0.5
    table = v1_v2(acc)
    assert table["raw"] == {"v1": 0.5, "v2": 1.0, "best_theta_safe": 0.3}  # tie 0.1..0.3: nearest 0.5


def write_manifest(tmp_path, make_video, rows):
    lines = ["video,label,square"]
    for name, kind, label, square in rows:
        if kind is not None:
            make_video(name, kind, n=6)
        lines.append(f"{name},{label},{square or ''}")
    m = tmp_path / "manifest.csv"
    m.write_text("\n".join(lines) + "\n")
    return m


def test_validate_end_to_end(tmp_path, make_video, fake_model, capsys):
    m = write_manifest(
        tmp_path,
        make_video,
        [
            ("safe1.avi", "safe", "safe", None),
            ("unsafe1.avi", "unsafe", "unsafe", 0.3),
            ("wrong.avi", "safe", "unsafe", None),  # a labelled-unsafe site the 'model' calls safe
            ("gone.avi", None, "safe", None),  # missing: reported and skipped
        ],
    )
    out_json, out_csv, plot = tmp_path / "v.json", tmp_path / "v.csv", tmp_path / "acc.png"
    rc = cli.main(["validate", str(m), "--json", str(out_json), "--csv", str(out_csv), "--plot", str(plot)])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert len(fake_model) == 1 and fake_model[0].calls == 18  # one model, inference once per frame
    assert "gone.avi FAILED" in err and "no such file" in err
    assert "[1/4] safe1.avi" in err
    data = json.loads(out_json.read_text())
    by_name = {Path(v["video"]).name: v for v in data["videos"]}
    assert by_name["safe1.avi"]["verdict"] == "safe" and by_name["unsafe1.avi"]["verdict"] == "unsafe"
    assert by_name["wrong.avi"]["correct"] is False
    assert len(data["failed"]) == 1
    assert data["table"]["raw"]["v1"] == pytest.approx(2 / 3)
    assert set(data["table"]) == set(COMBOS)
    assert set(data["accuracy"]["E1+E2"]) == {str(t) for t in SWEEP}
    rows = list(csv.DictReader(out_csv.open()))
    assert len(rows) == 3 * len(COMBOS) * len(SWEEP)
    assert plot.stat().st_size > 1000
    assert "V1 (θs=0.5)" in out and "E1+E2" in out
    assert "accuracy 0.667 (2/3)" in out


def test_validate_all_failing_is_an_error(tmp_path, make_video, fake_model, capsys):
    m = write_manifest(tmp_path, make_video, [("gone.avi", None, "safe", None)])
    rc = cli.main(["validate", str(m)])
    _, err = capsys.readouterr()
    assert rc == 2 and "no video could be validated" in err.splitlines()[-1]


def test_validate_missing_manifest(tmp_path, capsys):
    rc = cli.main(["validate", str(tmp_path / "none.csv")])
    _, err = capsys.readouterr()
    assert (
        rc == 2 and err.strip() == f"payload validate: error: manifest {tmp_path / 'none.csv'}: no such file"
    )


def test_plot_without_matplotlib_is_a_clear_error(tmp_path, make_video, fake_model, monkeypatch, capsys):
    import builtins

    real_import = builtins.__import__

    def no_matplotlib(name, *a, **k):
        if name.startswith("matplotlib"):
            raise ImportError(name)
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_matplotlib)
    m = write_manifest(tmp_path, make_video, [("a.avi", "safe", "safe", None)])
    rc = cli.main(["validate", str(m), "--plot", str(tmp_path / "p.png")])
    _, err = capsys.readouterr()
    assert rc == 2 and "matplotlib" in err and not fake_model  # fails before any inference


def test_sweep_equals_independent_evaluators():
    """The shared-mask sweep gives exactly what one SiteEvaluator per setting gives."""
    import dataclasses

    import numpy as np

    from payload.perception.pipeline import PostSettings, SiteEvaluator
    from payload.perception.validation import SweepEvaluator

    rng = np.random.default_rng(7)
    base = PostSettings(0.5, 0.5, e1_kernel=5, e2_history=3, square=0.5)
    sweep = SweepEvaluator(base)
    singles = {
        (c, t): SiteEvaluator(
            dataclasses.replace(base, theta_safe=t, theta_danger=round(1 - t, 10), e1=e1, e2=e2)
        )
        for c, (e1, e2) in COMBOS.items()
        for t in SWEEP
    }
    for _ in range(6):
        p_safe = rng.random((24, 24)).astype(np.float32)
        p_safe[8:16, 8:16] *= rng.random() * 0.8
        sweep.update(p_safe, 1 - p_safe, 1.0)
        for ev in singles.values():
            ev.judge(ev.unsafe(p_safe, 1 - p_safe), 0.5)
    preds = sweep.predictions()
    assert preds == {k: ev.vote.prediction for k, ev in singles.items()}
    assert len(set(preds.values())) > 3  # the settings really differ on this sequence


@pytest.mark.parametrize("flag", ["--csv", "--json", "--plot"])
def test_unwritable_output_fails_before_any_video_runs(tmp_path, make_video, fake_model, capsys, flag):
    """A long validation must not be thrown away at the end because one output path is bad."""
    m = write_manifest(tmp_path, make_video, [("safe1.avi", "safe", "safe", None)])
    other = tmp_path / "ok.json"
    for target, needle in ((tmp_path, "is a folder"), (tmp_path / "no" / "x.out", "does not exist")):
        argv = ["validate", str(m), flag, str(target)]
        rc = cli.main(argv if flag == "--json" else [*argv, "--json", str(other)])
        _, err = capsys.readouterr()
        assert rc == 2 and err.count("\n") == 1 and err.startswith(f"payload validate: error: {flag} "), err
        assert needle in err
    assert fake_model == [] and not other.exists()


def test_ctrl_c_reports_and_saves_the_videos_already_finished(
    tmp_path, make_video, monkeypatch, fake_backend, capsys
):
    class Interrupted(fake_backend):
        def infer(self, frame):
            if self.calls == 8:  # during the second video (6 frames each)
                raise KeyboardInterrupt
            return super().infer(frame)

    meta = ModelMetadata(input_height=64, input_width=64, theta_safe=0.5, theta_danger=0.5)
    monkeypatch.setattr(validate, "open_model", lambda cfg: (Interrupted(64), meta, Path("fake")))
    rows = [(name, "safe", "safe", None) for name in ("a.avi", "b.avi", "c.avi")]
    m = write_manifest(tmp_path, make_video, rows)
    out_json = tmp_path / "v.json"
    rc = cli.main(["validate", str(m), "--json", str(out_json)])
    out, err = capsys.readouterr()
    assert rc == 130 and "Traceback" not in err
    assert f"interrupted after 1 of 3 videos; the results above and --json {out_json} cover" in err
    data = json.loads(out_json.read_text())
    assert data["interrupted"] is True and [Path(v["video"]).name for v in data["videos"]] == ["a.avi"]
    assert "a.avi" in out


def test_truncated_video_is_validated_with_a_warning(tmp_path, make_video, fake_model, capsys):
    video = make_video("full.avi", "safe", n=30)
    (tmp_path / "cut.avi").write_bytes(video.read_bytes()[: video.stat().st_size // 2])
    m = tmp_path / "m.csv"
    m.write_text("video,label\ncut.avi,safe\nfull.avi,safe\n")
    rc = cli.main(["validate", str(m)])
    _, err = capsys.readouterr()
    assert rc == 0, err
    warnings = [line for line in err.splitlines() if line.startswith("warning: ")]
    assert len(warnings) == 1 and "cut.avi ended after" in warnings[0] and "of the 30 frames" in warnings[0]


def test_paper_table_puts_model_metrics_beside_v1_v2():
    from payload.perception.validation import PAPER_RESULTS, format_paper_table

    summary = {"E1+E2": {"v1": 0.5, "v2": 0.75, "best_theta_safe": 0.3}}
    text = format_paper_table({"test_accuracy": 0.9, "test_loss": 0.25}, summary, "E1+E2")
    ours, paper = text.splitlines()[1:3]
    assert ours.split()[2:] == ["-", "0.900", "-", "0.250", "0.500", "0.750"]
    assert paper.split()[1:] == [
        f"{PAPER_RESULTS[k]:.3f}"
        for k in ("train_accuracy", "test_accuracy", "train_loss", "test_loss", "v1", "v2")
    ]
    assert "E1+E2" in text.splitlines()[-1]


def test_gamma_table_is_monotone_fixes_the_ends_and_gamma_one_is_the_identity():
    assert np.array_equal(gamma_table(1.0), np.arange(256, dtype=np.uint8))
    for g in (0.3, 0.7, 1.4, 4.0):
        lut = gamma_table(g).astype(int)
        assert lut[0] == 0 and lut[255] == 255 and np.all(np.diff(lut) >= 0)
        assert (lut[128] > 128) == (g < 1)  # < 1 brightens, > 1 darkens
    assert gamma_table(2.0)[128] == round(255 * (128 / 255) ** 2)


def test_exposure_changes_what_the_pipeline_sees(tmp_path, make_video, fake_model, capsys):
    # the fake model calls bright safe: a bright safe site darkened (gamma 8: 220 -> about 77) reads unsafe
    m = write_manifest(tmp_path, make_video, [("safe1.avi", "safe", "safe", None)])
    verdicts = {}
    for gamma in (None, 1.0, 8.0):
        out_json = tmp_path / f"v{gamma}.json"
        args = ["validate", str(m), "--json", str(out_json)] + (
            [] if gamma is None else ["--exposure", str(gamma)]
        )
        assert cli.main(args) == 0
        data = json.loads(out_json.read_text())
        assert data["exposure_gamma"] == gamma
        verdicts[gamma] = data["videos"][0]["verdict"]
    capsys.readouterr()
    assert verdicts == {None: "safe", 1.0: "safe", 8.0: "unsafe"}


@pytest.mark.parametrize("gamma", ["0", "-1", "20", "nan"])
def test_bad_exposure_is_one_line_before_any_video(tmp_path, make_video, fake_model, capsys, gamma):
    m = write_manifest(tmp_path, make_video, [("safe1.avi", "safe", "safe", None)])
    rc = cli.main(["validate", str(m), "--exposure", gamma])
    _, err = capsys.readouterr()
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--exposure" in err and not fake_model
