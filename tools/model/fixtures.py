"""Build the committed fixture models with the real TF converter: `python -m tools.model.fixtures`.

Each fixture is a preset with random-but-seeded (untrained) weights, quantized to uint8 I/O and
int8 internals against a representative set of structured images, and written with its metadata
JSON to tests/fixtures/models/. The paper fixture is also copied to models/landing_unet.* as a
clearly labelled placeholder until the trained model replaces it (see models/README.md).
"""

from __future__ import annotations

import argparse
import shutil
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tools.model.meta import INPUT_OFFSET, INPUT_SCALE, metadata_for, write_model
from tools.model.quantize import quantize_keras, representative_from_images
from tools.model.synthetic import structured_images
from tools.model.unet import UNetSpec, build_unet, preset

if TYPE_CHECKING:
    import keras

REPO = Path(__file__).resolve().parents[2]
FIXTURE_DIR = REPO / "tests" / "fixtures" / "models"
MODELS_DIR = REPO / "models"
REPRESENTATIVE_COUNT = 16


@dataclass(frozen=True)
class Fixture:
    """One fixture model: file stem, architecture and weight seed."""

    stem: str
    spec: UNetSpec
    seed: int


def fixtures() -> list[Fixture]:
    """The fixture set. Sizes and alphas differ on purpose so the runtime sees several shapes."""
    return [
        # As the author built it: 512x512, 16-filter bridge, alpha 0 (PReLU == ReLU).
        Fixture("unet_paper", preset("paper"), seed=6),
        Fixture("unet_3stage", preset("3stage", height=256, width=256, alpha=0.1), seed=7),
        # Non-square on purpose: catches H/W mix-ups.
        Fixture("unet_wide", preset("wide", height=128, width=192, alpha=0.2), seed=8),
        Fixture("unet_logistic", preset("logistic", height=256, width=256, alpha=0.1), seed=9),
    ]


def spread_head(model: keras.Model, images: list[np.ndarray], target_std: float = 2.0) -> None:
    """Rescale the untrained 1x1 head so its logits spread about `target_std` around zero.

    Random weights give logits near 0, i.e. probabilities all about 0.5 with a handful of distinct
    output codes: a weak test of the integer kernels upstream. Spreading the logits makes the
    output vary over most of its uint8 range, so an upstream mismatch shows at the output.
    """
    import keras

    head = model.get_layer("head")
    features = keras.Model(model.inputs, head.input)
    x = np.stack([im.astype(np.float32) * np.float32(INPUT_SCALE) for im in images])[..., None]
    f = np.asarray(features.predict(x, batch_size=1, verbose=0))
    kernel, bias = head.get_weights()
    logits = f.reshape(-1, f.shape[-1]) @ kernel.reshape(kernel.shape[-2], kernel.shape[-1])
    if logits.shape[1] == 2:
        spread = float(np.std(logits[:, 1] - logits[:, 0])) or 1.0
    else:
        spread = float(np.std(logits)) or 1.0
    gain = target_std / spread
    new_bias = -gain * logits.mean(axis=0)
    head.set_weights([kernel * gain, new_bias.astype(bias.dtype)])


def build_fixture(fx: Fixture, out_dir: Path) -> Path:
    """Build, quantize and write one fixture; returns the .tflite path."""
    model = build_unet(fx.spec, seed=fx.seed)
    images = structured_images(REPRESENTATIVE_COUNT, fx.spec.height, fx.spec.width, seed=fx.seed + 1000)
    spread_head(model, images[:4])
    flatbuffer = quantize_keras(model, representative_from_images(images, INPUT_SCALE, INPUT_OFFSET))
    meta = metadata_for(
        fx.spec,
        fx.stem,
        extra={
            "fixture": True,
            "weights": f"random, untrained (keras seed {fx.seed}); head rescaled to logit std 2",
            "representative": (
                f"{REPRESENTATIVE_COUNT} structured synthetic images (seed {fx.seed + 1000}) "
                "plus a 0..255 ramp"
            ),
            "command": "python -m tools.model.fixtures",
        },
    )
    path = out_dir / f"{fx.stem}.tflite"
    write_model(path, flatbuffer, meta)
    return path


def install_placeholder(paper_fixture: Path, models_dir: Path) -> Path:
    """Copy the untrained paper fixture to models/landing_unet.* marked {"placeholder": true}."""
    from payload.model.metadata import load_metadata

    target = models_dir / "landing_unet.tflite"
    models_dir.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(paper_fixture, target)
    meta = load_metadata(paper_fixture)
    extra = dict(meta.extra)
    extra.update(
        placeholder=True,
        note="UNTRAINED placeholder (random weights) so replay works; replace with the trained model.",
    )
    (target.with_suffix(".json")).write_text(replace(meta, name="landing_unet", extra=extra).to_json() + "\n")
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.model.fixtures", description=__doc__)
    parser.add_argument("--out", type=Path, default=FIXTURE_DIR, help="fixture folder (%(default)s)")
    parser.add_argument("--only", nargs="*", help="fixture stems to build (default: all)")
    parser.add_argument(
        "--placeholder",
        action="store_true",
        help="also copy unet_paper to models/landing_unet.* as placeholder",
    )
    args = parser.parse_args(argv)
    built = {}
    for fx in fixtures():
        if args.only and fx.stem not in args.only:
            continue
        path = build_fixture(fx, args.out)
        built[fx.stem] = path
        print(f"{path}  {path.stat().st_size / 1024:.0f} KiB")
    if args.placeholder and "unet_paper" in built:
        print(install_placeholder(built["unet_paper"], MODELS_DIR))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
