"""Dataset fixtures: a small labelled procedural scene (made by the tests, no files needed)."""

from __future__ import annotations

import numpy as np
import pytest

from tools.dataset.features import FeatureOptions
from tools.dataset.labels import LabelOptions
from tools.dataset.scene import LabelledScene, procedural_scene
from tools.dataset.terrain import TerrainOptions

SMALL_TERRAIN = TerrainOptions(size_m=48.0, spacing_m=0.25)


@pytest.fixture(scope="session")
def small_scene() -> LabelledScene:
    """A 48 m procedural terrain, labelled by the real pipeline (a few seconds)."""
    return procedural_scene(3, SMALL_TERRAIN, LabelOptions(), FeatureOptions())


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(0)
