"""`python -m tools.model average A.keras B.keras --weight W --out C.keras`: the weight-space average
(1 - W) * A + W * B of two Keras models of one architecture.

Meant for two points of one fine-tuning run (its start and its end, as `warmstart` recovers them
with `--unequalize`): averaging a fine-tuned network with the one it started from often keeps what
the fine-tune gained on its own data and loses less on data unlike it (a weight-space ensemble,
"WiSE-FT"). Two networks trained apart have no shared parametrization, and their average is
noise; the verb only checks that the layers and shapes match.

When either input has a training record (`best.train.json` beside `best.keras`), the output gets one
too (`C.train.json`, what `convert` reads): the architecture and data of that record, the average's
recipe with both inputs' training, and no metrics (they described the inputs, not the average).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from tools.model.convert import training_sidecar


def average_into(a: Any, b: Any, weight: float) -> Any:
    """Set `a`'s weights to (1 - weight) * a + weight * b, layer by layer; returns `a`."""
    if [ly.name for ly in a.layers] != [ly.name for ly in b.layers]:
        raise ValueError("the two models have different layers")
    for la, lb in zip(a.layers, b.layers, strict=True):
        wa, wb = la.get_weights(), lb.get_weights()
        if [w.shape for w in wa] != [w.shape for w in wb]:
            raise ValueError(
                f"layer {la.name}: shapes differ ({[w.shape for w in wa]} vs {[w.shape for w in wb]})"
            )
        if wa:
            la.set_weights([(1.0 - weight) * x + weight * y for x, y in zip(wa, wb, strict=True)])
    return a


def average_record(first: Path, second: Path, weight: float) -> dict[str, Any] | None:
    """The training record of the average of `first` and `second`, or None when neither has one."""
    records = []
    for path in (first, second):
        side = training_sidecar(path)
        records.append(json.loads(side.read_text()) if side.is_file() else {})
    base = records[1] or records[0]
    if not base:
        return None
    recipe = {"first": str(first), "second": str(second), "weight_of_second": weight}
    recipe |= {"first_training": records[0].get("training"), "second_training": records[1].get("training")}
    return {**base, "training": {"weight_average": recipe}, "metrics": {}}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The verb's options."""
    p.add_argument("first", type=Path, help="Keras model A (.keras), weight 1 - W")
    p.add_argument("second", type=Path, help="Keras model B (.keras) of the same architecture, weight W")
    p.add_argument("--weight", type=float, required=True, metavar="W", help="B's share, 0..1")
    p.add_argument("--out", type=Path, required=True, help="Keras model to write (.keras)")


def main(args: argparse.Namespace) -> int:
    """Write the averaged model; 2 with one line when the models do not match or cannot be read."""
    try:
        if not 0.0 <= args.weight <= 1.0:
            raise ValueError(f"--weight {args.weight} must be within 0..1")
        import keras

        models = []
        for path in (args.first, args.second):
            if not path.is_file():
                raise ValueError(f"{path}: no such file")
            models.append(keras.models.load_model(path, compile=False))
        average_into(models[0], models[1], args.weight).save(args.out)
        record = average_record(args.first, args.second, args.weight)
        if record is not None:
            training_sidecar(args.out).write_text(json.dumps(record, indent=2) + "\n")
    except (ValueError, OSError) as exc:
        print(f"average: error: {exc}", file=sys.stderr)
        return 2
    print(
        f"wrote {args.out} ({1 - args.weight:g} x {args.first.name} + {args.weight:g} x {args.second.name})"
    )
    return 0
