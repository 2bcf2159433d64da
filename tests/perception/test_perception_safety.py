"""Safety regressions of the perception settings: thresholds from model metadata are checked too."""

from __future__ import annotations

import math

import numpy as np
import pytest

from payload.config import PerceptionConfig
from payload.errors import ModelError
from payload.model.metadata import ModelMetadata
from payload.perception import masks
from payload.perception.pipeline import settings_from_config


@pytest.mark.parametrize("ts,td", [(-0.2, 0.5), (0.5, 1.5), (math.nan, 0.5), (0.5, math.nan)])
def test_metadata_thresholds_outside_0_1_are_refused(ts, td):
    meta = ModelMetadata(name="m", input_height=8, input_width=8, theta_safe=ts, theta_danger=td)
    with pytest.raises(ModelError, match="model metadata theta"):
        settings_from_config(PerceptionConfig(theta_safe=-1.0, theta_danger=-1.0), meta)


def test_nan_probabilities_are_unsafe():
    p = np.array([[np.nan, 0.9]], np.float32)
    unsafe = masks.unsafe_mask(p, 1.0 - p, 0.5, 0.5)
    assert unsafe.tolist() == [[True, False]]
