"""The shipped model's decisions on the bundled sample flight, against the sample's per-frame truth.

payload/data/sample.json records, per frame, the true safe fraction of the central square
(`truth_square_px` source pixels); the truth verdict is the same majority rule the pipeline uses.
The model runs with its own metadata and the default configuration (E1 + E2), as `payload replay`
would. The thresholds below were measured on the shipped model (see the comment at them).
Re-measure them when the model changes (the emulator and LiteRT are
bit-exact, so the numbers do not depend on the backend) and keep them no lower than measured.
"""

from __future__ import annotations

import json

import pytest

# Measured with the round 20 real-imagery model (issue 9, fourth version, sha256 6a26d645...) at its
# metadata's θs 0.7, chosen on the real validation set for no unsafe site called safe with any
# post-processing: 92 of 100 frames agree, 35 of the 43 truly safe frames judged safe, 0 unsafe
# frames judged safe (at θs 0.5: 66 / 42 / 33; 0.6: 94 / 37 / 0). The third version (45cf6807...)
# gave 94 / 37 / 0 at θs 0.7, the second (ad268b39...) 87 / 30 / 0. The bounds sit just under the
# measured values.
MIN_AGREEMENT = 0.9  # fraction of frames whose square verdict equals the truth
MIN_SAFE_FRAMES = 33  # truly safe frames judged safe: the sample must show landable ground (measured 35)
MAX_FALSE_SAFE = 0  # frames judged safe whose square is truly unsafe (measured: 0)


@pytest.mark.slow
def test_shipped_model_square_verdicts_agree_with_the_sample_truth():
    from payload import paths
    from payload.config import PerceptionConfig
    from payload.model.backends import open_backend
    from payload.model.metadata import load_metadata
    from payload.perception.pipeline import Perception
    from payload.perception.verdict import square_is_safe
    from payload.perception.video import VideoReader

    truth = json.loads(paths.sample_video().with_suffix(".json").read_text())
    want = [square_is_safe(f) for f in truth["central_square_safe_fraction"]]
    assert 0 < sum(want) < len(want)  # the flight has both: a verdict-blind model cannot pass

    model = paths.default_model()
    backend = open_backend(model, "auto", 2, "")
    try:
        cfg = PerceptionConfig(square=float(truth["truth_square_px"]))
        perception = Perception(load_metadata(model), cfg, backend.input)
        got = []
        with VideoReader(paths.sample_video()) as reader:
            for _, t, frame in reader.frames():
                d = perception.decide(backend.infer(perception.preprocess(frame)), t, frame.shape)
                got.append(d.square_safe)
    finally:
        backend.close()
    assert len(got) == len(want) == truth["frames"]
    agreement = sum(g == w for g, w in zip(got, want, strict=True)) / len(want)
    false_safe = [i for i, (g, w) in enumerate(zip(got, want, strict=True)) if g and not w]
    assert agreement >= MIN_AGREEMENT, f"agreement {agreement:.2f}"
    assert len(false_safe) <= MAX_FALSE_SAFE, f"frames judged safe but unsafe: {false_safe}"
    safe_seen = sum(g and w for g, w in zip(got, want, strict=True))
    assert safe_seen >= MIN_SAFE_FRAMES, f"only {safe_seen} of {sum(want)} truly safe frames judged safe"
