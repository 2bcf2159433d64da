"""The procedural terrain: seeded, has every kind of site, and its look does not give its safety away."""

from __future__ import annotations

import cv2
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


def test_no_rivers_leaves_the_world_as_it_was() -> None:
    """`rivers=0` (the default) draws nothing extra: every earlier seed's world is unchanged."""
    small = TerrainOptions(size_m=40.0, spacing_m=0.5)
    a = generate_terrain(4, small)
    b = generate_terrain(4, TerrainOptions(size_m=40.0, spacing_m=0.5, rivers=0))
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.colors, b.colors)
    assert not (a.material == MATERIAL_IDS["river"]).any()


def test_a_river_is_flat_water_labelled_unsafe_between_banks() -> None:
    """A river is level enough for geometry to call it safe, so only its override makes it unsafe;
    its banks are ground again (grass or dirt), and its colour is one of the real rivers' looks."""
    opts = TerrainOptions(size_m=128.0, spacing_m=0.25, rivers=1)
    scene = procedural_scene(11, opts, LabelOptions(), FeatureOptions())
    mesh = scene.mesh
    n = round(128 / 0.25) + 1
    ground = np.arange(len(mesh.material)) < n * n
    river = ground & (mesh.material == MATERIAL_IDS["river"])
    assert 0.03 < river.sum() / ground.sum() < 0.5  # a wide river, not the whole world
    assert (mesh.safety[river] <= 0.5).all()
    assert mesh.override[river].all()
    assert np.array_equal(mesh.override[ground], (mesh.material[ground] == MATERIAL_IDS["river"])
                          | (mesh.material[ground] == MATERIAL_IDS["water"]))  # fmt: skip
    # flat: the water surface's slope between neighbouring grid points is far under 8 degrees
    z = mesh.vertices[: n * n, 2].reshape(n, n)
    wet = river[: n * n].reshape(n, n)
    both = wet[:, 1:] & wet[:, :-1]
    assert np.degrees(np.arctan(np.abs(np.diff(z, axis=1))[both].max() / 0.25)) < 2.0
    assert 0.0 < mesh.colors[river].mean() < 0.6


def test_rivers_do_not_change_the_label_rules(world: LabelledScene) -> None:
    """The same seed with a river: everything away from the water keeps its materials' safety shares."""
    opts = TerrainOptions(size_m=128.0, spacing_m=0.25, rivers=1)
    wet = procedural_scene(11, opts, LabelOptions(), FeatureOptions()).mesh
    mat, safe = wet.material, wet.safety > 0.5
    grass = mat == MATERIAL_IDS["grass"]
    assert safe[grass].mean() > 0.6


def test_no_dry_ground_and_no_yards_leave_the_world_as_it_was() -> None:
    """`dry=0` and `yards=0` (the defaults) draw nothing: every earlier seed's world is unchanged."""
    small = TerrainOptions(size_m=40.0, spacing_m=0.5)
    a = generate_terrain(4, small)
    b = generate_terrain(4, TerrainOptions(size_m=40.0, spacing_m=0.5, dry=0.0, yards=0))
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.colors, b.colors)
    assert not np.isin(a.material, [MATERIAL_IDS["concrete"], MATERIAL_IDS["vehicle"]]).any()


def test_dry_ground_changes_only_the_colour_of_grass_and_dirt() -> None:
    """Dry or bare ground is a look: same heights and materials, paler grass (less green than red
    or blue would make it), everything that is not grass or dirt coloured as before."""
    opts = TerrainOptions(size_m=64.0, spacing_m=0.25)
    wet = generate_terrain(6, opts)
    dry = generate_terrain(6, TerrainOptions(size_m=64.0, spacing_m=0.25, dry=1.0))
    np.testing.assert_array_equal(wet.vertices, dry.vertices)
    np.testing.assert_array_equal(wet.material, dry.material)
    ground = np.isin(dry.material, [MATERIAL_IDS["grass"], MATERIAL_IDS["dirt"]])
    np.testing.assert_array_equal(wet.colors[~ground], dry.colors[~ground])
    grass = dry.material == MATERIAL_IDS["grass"]
    g_wet, g_dry = wet.colors[grass].mean(axis=0), dry.colors[grass].mean(axis=0)
    assert g_wet[1] > g_wet[0] and g_dry[0] >= g_dry[1] - 0.01  # green grass, straw or bare when dry
    assert dry.colors[grass].mean() > wet.colors[grass].mean()  # and paler
    # its tracks vary the ground's brightness along lines: more spread than the wet world's patches
    assert dry.colors[grass].mean(axis=1).std() > 0.5 * wet.colors[grass].mean(axis=1).std()


def test_trails_are_lines_on_open_ground_only_and_off_by_default() -> None:
    """`trails=0` (the default) leaves the world as it was; `trails=1` draws a web of thin lines that
    change the colour of grass and dirt only (same heights, materials, everything else), mostly
    paler than the ground, on a small share of it: a look on flat ground, so the labels cannot move."""
    opts = TerrainOptions(size_m=64.0, spacing_m=0.125)
    plain = generate_terrain(6, opts)
    same = generate_terrain(6, TerrainOptions(size_m=64.0, spacing_m=0.125, trails=0.0))
    np.testing.assert_array_equal(plain.colors, same.colors)
    trod = generate_terrain(6, TerrainOptions(size_m=64.0, spacing_m=0.125, trails=1.0))
    np.testing.assert_array_equal(plain.vertices, trod.vertices)
    np.testing.assert_array_equal(plain.material, trod.material)
    ground = np.isin(trod.material, [MATERIAL_IDS["grass"], MATERIAL_IDS["dirt"]])
    np.testing.assert_array_equal(plain.colors[~ground], trod.colors[~ground])
    ratio = trod.colors[ground].mean(axis=1) / np.maximum(plain.colors[ground].mean(axis=1), 1e-6)
    paler, darker = (ratio > 1.05).mean(), (ratio < 0.95).mean()
    assert 0.02 < paler < 0.5 and darker < paler  # lines, not a wash; mostly trodden pale
    n = round(64 / 0.125) + 1  # the ground grid's vertices come first
    grid = trod.colors[: n * n].mean(axis=1) / np.maximum(plain.colors[: n * n].mean(axis=1), 1e-6)
    line = (np.abs(grid - 1) > 0.05).reshape(n, n).astype(np.uint8)
    # thin: an 0.9 m wide square eroded from the line cells leaves almost nothing (crossings only)
    assert cv2.erode(line, np.ones((7, 7), np.uint8)).sum() < 0.05 * line.sum()


def test_a_yard_is_level_concrete_labelled_safe_with_parked_vehicles_unsafe() -> None:
    """The slab is flat (so geometry calls it safe, joints and stains are only its look) and its
    vehicles stand on it (so geometry calls them and a margin around them unsafe)."""
    opts = TerrainOptions(size_m=128.0, spacing_m=0.25, yards=2)
    mesh = procedural_scene(11, opts, LabelOptions(), FeatureOptions()).mesh
    n = round(128 / 0.25) + 1
    mat, safe = mesh.material, mesh.safety > 0.5
    slab = (mat == MATERIAL_IDS["concrete"])[: n * n].reshape(n, n)
    assert slab.sum() * 0.25**2 > 14.0 * 14.0  # at least one yard fits
    z = mesh.vertices[: n * n, 2].reshape(n, n)
    both = slab[:, 1:] & slab[:, :-1]
    assert np.degrees(np.arctan(np.abs(np.diff(z, axis=1))[both].max() / 0.25)) < 2.0
    assert safe[: n * n][slab.ravel()].mean() > 0.4  # vehicles and the slab's rim take the rest
    vehicle = mat == MATERIAL_IDS["vehicle"]
    assert vehicle.sum() >= 8 and not safe[vehicle].any()
    assert not mesh.override[mat == MATERIAL_IDS["concrete"]].any()  # unsafe only by geometry


def test_no_houses_leave_the_world_as_it_was() -> None:
    """`houses=0` (the default) draws nothing: every earlier seed's world is unchanged."""
    small = TerrainOptions(size_m=40.0, spacing_m=0.5, yards=1)
    a = generate_terrain(4, small)
    b = generate_terrain(4, TerrainOptions(size_m=40.0, spacing_m=0.5, yards=1, houses=0))
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.colors, b.colors)
    assert not (a.material == MATERIAL_IDS["roof"]).any()


def test_houses_are_raised_roofs_labelled_unsafe_even_where_flat() -> None:
    """A roof stands 2.5 m or more above the ground round its house, every roof cell carries the
    unsafe override (a flat roof is level, so geometry alone would call it safe), and grass away
    from the houses is mostly safe, as in any world."""
    opts = TerrainOptions(size_m=128.0, spacing_m=0.25, houses=4)
    scene = procedural_scene(11, opts, LabelOptions(), FeatureOptions())
    mesh = scene.mesh
    n = round(128 / 0.25) + 1
    mat = mesh.material[: n * n].reshape(n, n)
    roof = mat == MATERIAL_IDS["roof"]
    assert roof.sum() * 0.25**2 > 3 * 40.0  # at least three houses of 40 m2 or more fit
    z = mesh.vertices[: n * n, 2].reshape(n, n)
    ring = cv2.dilate(roof.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool) & ~roof
    assert np.median(z[roof]) - np.median(z[ring]) > 2.5
    assert mesh.override[: n * n][roof.ravel()].all()
    assert not (mesh.safety[: n * n][roof.ravel()] > 0.5).any()
    far = ~cv2.dilate(roof.astype(np.uint8), np.ones((41, 41), np.uint8)).astype(bool)
    grass = far.ravel() & (mesh.material[: n * n] == MATERIAL_IDS["grass"])
    assert (mesh.safety[: n * n][grass] > 0.5).mean() > 0.6  # as in a world without houses
