"""Record `payload validate --json` results in a model's metadata (extra.validation).

`python -m tools.model.validation models/landing_unet.tflite out/validate.json [--videos DESC]`

Keeps the V1 (θs = θd = 0.5) and V2 (best θs of the sweep) accuracies per post-processing
variant (raw, E1, E2, E1+E2) and the number of videos, so the model card's numbers live beside
the model they describe.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

from payload.model.metadata import load_metadata, metadata_path


def validation_record(report: dict[str, Any], videos: str = "") -> dict[str, Any]:
    """The part of a `payload validate` JSON report worth keeping in model metadata."""
    table = report.get("table")
    if not isinstance(table, dict) or not table:
        raise ValueError("not a `payload validate --json` report: no 'table'")
    per_video = report.get("videos", [])
    return {
        "videos": len(per_video),
        "failed": len(report.get("failed", [])),
        "description": videos,
        "table": {k: {kk: round(float(vv), 4) for kk, vv in v.items()} for k, v in table.items()},
    }


def attach(model: Path, report_path: Path, videos: str = "") -> dict[str, Any]:
    """Write the validation record into the metadata JSON beside `model`; returns it."""
    record = validation_record(json.loads(report_path.read_text()), videos)
    meta = load_metadata(model)
    extra = dict(meta.extra)
    extra["validation"] = record
    metadata_path(model).write_text(dataclasses.replace(meta, extra=extra).to_json() + "\n")
    return record


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.model.validation", description=__doc__)
    p.add_argument("model", type=Path)
    p.add_argument("report", type=Path, help="JSON from payload validate --json")
    p.add_argument("--videos", default="", help="what the videos are (kept in the metadata)")
    args = p.parse_args(argv)
    try:
        record = attach(args.model, args.report, args.videos)
    except (OSError, ValueError) as exc:
        print(f"validation: error: {exc}")
        return 2
    print(json.dumps(record, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
