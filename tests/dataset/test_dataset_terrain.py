"""The procedural terrain: seeded, has every kind of site, and its look does not give its safety away."""

from __future__ import annotations

import numpy as np
import pytest

from tools.dataset.features import FeatureOptions
from tools.dataset.labels import LabelOptions
from tools.dataset.scene import LabelledScene, procedural_scene
from tools.dataset.terrain import MATERIAL_IDS, TerrainOptions, generate_terrain

COARSE = TerrainOptions(size_m=128.0, spacing_m=0.25)


@pytest.fixture(scope="module")
def world() -> LabelledScene:
    return procedural_scene(11, COARSE, LabelOptions(), FeatureOptions())


def test_same_seed_same_terrain() -> None:
    small = TerrainOptions(size_m=40.0, spacing_m=0.5)
    a, b, c = generate_terrain(4, small), generate_terrain(4, small), generate_terrain(5, small)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.colors, b.colors)
    assert a.vertices.shape != c.vertices.shape or not np.array_equal(a.vertices, c.vertices)


def test_every_kind_of_site_is_present(world: LabelledScene) -> None:
    present = set(np.unique(world.mesh.material))
    for name in ("grass", "dirt", "asphalt", "marking", "gravel", "lava", "rock", "bush", "tree", "water",
                 "person", "post"):  # fmt: skip
        assert MATERIAL_IDS[name] in present, name
    assert np.array_equal(world.mesh.override, world.mesh.material == MATERIAL_IDS["water"])


def test_labels_come_from_geometry_not_appearance(world: LabelledScene) -> None:
    """Same-looking gravel is both safe (level) and unsafe (slopes); white markings are flat and safe;
    water is unsafe only through its override; tall things are unsafe."""
    mat, safe = world.mesh.material, world.mesh.safety > 0.5
    ground = np.arange(len(mat)) < (round(128 / 0.25) + 1) ** 2  # height-field vertices, not boxes

    def share(name: str) -> float:
        sel = ground & (mat == MATERIAL_IDS[name])
        return float(safe[sel].mean())

    assert 0.15 < share("gravel") < 0.85
    gravel = ground & (mat == MATERIAL_IDS["gravel"])
    np.testing.assert_allclose(world.mesh.colors[gravel & safe].mean(axis=0),
                               world.mesh.colors[gravel & ~safe].mean(axis=0), atol=0.03)  # fmt: skip
    assert share("marking") > 0.6 and share("asphalt") > 0.6 and share("grass") > 0.6
    assert share("water") == 0.0
    assert share("tree") < 0.1 and share("lava") < 0.3
    assert (world.mesh.safety[mat == MATERIAL_IDS["person"]] <= 0.5).all()
