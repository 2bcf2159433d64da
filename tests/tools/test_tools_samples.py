"""Reading data set directories (the dataset tool's layout) without TensorFlow."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from tools.model import samples as ds
from tools.model.synthetic import structured_images, toy_mask, write_toy_dataset


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toy"), {"train": 3, "test": 2, "representative": 1}, 32)


def test_loads_every_split(toy):
    samples = ds.load_samples(toy)
    assert ds.summary(samples) == {"train": 3, "test": 2, "representative": 1}
    for s in samples:
        assert s.image.is_file() and s.mask.is_file()
    assert len(ds.split(samples, "test")) == 2


def test_index_json_and_bare_file_names(tmp_path, toy):
    rows = [{"image": "train_0000.png", "mask": "train_0000.png", "split": "train"}]
    for sub in ("images", "masks"):
        (tmp_path / sub).mkdir()
        (tmp_path / sub / "train_0000.png").write_bytes((toy / sub / "train_0000.png").read_bytes())
    (tmp_path / "index.json").write_text(json.dumps({"samples": rows}))
    (s,) = ds.load_samples(tmp_path)
    assert s.image == tmp_path / "images" / "train_0000.png"
    assert s.mask == tmp_path / "masks" / "train_0000.png"


def test_missing_index_says_how_to_build_one(tmp_path):
    with pytest.raises(ds.DatasetError, match=r"tools\.dataset build"):
        ds.load_samples(tmp_path)


def test_unknown_split_is_rejected(tmp_path):
    (tmp_path / "index.csv").write_text("image,mask,split\na.png,a.png,validation\n")
    with pytest.raises(ds.DatasetError, match="validation"):
        ds.load_samples(tmp_path)


def test_empty_split_is_an_error(toy):
    samples = [s for s in ds.load_samples(toy) if s.split != "test"]
    with pytest.raises(ds.DatasetError, match="test"):
        ds.split(samples, "test")


def test_mask_rule_is_the_authors(tmp_path):
    """(127, 255] is safe, [0, 127] is not (peers-and-limits §1.4)."""
    m = np.array([[0, 127, 128, 255]], np.uint8)
    cv2.imwrite(str(tmp_path / "m.png"), m)
    assert ds.read_mask(tmp_path / "m.png").tolist() == [[False, False, True, True]]


def test_fit_to_keeps_masks_binary():
    mask = toy_mask(structured_images(1, 64, 64, seed=3)[0]) > 127
    small = ds.fit_to(mask, 32, 48, nearest=True)
    assert small.dtype == bool and small.shape == (32, 48)
    assert ds.fit_to(mask, 64, 64) is mask


def test_structured_images_are_reproducible_and_not_noise():
    a, b = structured_images(2, 64, 64, seed=1), structured_images(2, 64, 64, seed=1)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    img = a[0].astype(np.float32)
    # Neighbouring pixels correlate strongly in structured images (white noise: ~0).
    corr = np.corrcoef(img[:, :-1].ravel(), img[:, 1:].ravel())[0, 1]
    assert corr > 0.5


def test_several_directories_concatenate(tmp_path):
    a = write_toy_dataset(tmp_path / "a", {"train": 2, "test": 1}, 32, seed=1)
    b = write_toy_dataset(tmp_path / "b", {"train": 1, "test": 2}, 32, seed=2)
    both = ds.load_samples([a, b])
    assert ds.summary(both) == {"train": 3, "test": 3, "representative": 0}
    assert {s.image.parent.parent for s in both} == {a, b}


@pytest.mark.parametrize(("n", "count"), [(10, 3), (7, 7), (5, 0), (4, 9), (100, 10)])
def test_spread_draws_evenly_from_the_whole_list(n, count):
    items = list(range(n))
    chosen = ds.spread(items, count)
    assert len(chosen) == (n if count <= 0 or count >= n else count)
    assert chosen == sorted(set(chosen)) and chosen[0] == 0
    if 0 < count < n:
        assert chosen[-1] >= n - n // count - 1  # reaches the end of the list, not just its head


def _colour_copy(src, dst):
    """`src` (a gray toy data set) with every image written as a tinted RGB PNG."""
    import shutil

    shutil.copytree(src, dst)
    for img in (dst / "images").glob("*.png"):
        g = cv2.imread(str(img), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(img), np.dstack([g // 2, g, 255 - g]))  # B, G, R
    return dst


def test_colour_images_read_as_rgb_and_gray_as_gray(tmp_path, toy):
    colour = _colour_copy(toy, tmp_path / "colour")
    s = ds.load_samples(colour)[0]
    rgb = ds.read_image(s.image, 3)
    g = ds.read_image(ds.load_samples(toy)[0].image, 1)
    assert rgb.shape == (*g.shape, 3)
    assert np.array_equal(rgb[..., 0], 255 - g) and np.array_equal(rgb[..., 2], g // 2)  # R, B in RGB order
    assert ds.image_channels(ds.load_samples(colour)) == 3
    assert ds.image_channels(ds.load_samples(toy)) == 1


def test_gray_and_colour_data_sets_do_not_mix(tmp_path, toy):
    colour = _colour_copy(toy, tmp_path / "colour")
    with pytest.raises(ds.DatasetError, match="mix gray and colour"):
        ds.image_channels(ds.load_samples([toy, colour]))


def test_a_gray_first_kernel_warms_an_rgb_network_as_the_gray_one_on_luma():
    """warm_weights: a [3, 3, 1, f] kernel becomes [3, 3, 3, f] so that the RGB convolution of any
    patch equals the gray convolution of its luma (the weights the gray data sets used); every
    other weight is passed on as it is, and a shape it cannot map is a one-line error."""
    from tools.dataset.render import LUMA
    from tools.model.train import warm_weights

    rng = np.random.default_rng(0)
    kernel, bias = rng.normal(size=(3, 3, 1, 8)), rng.normal(size=8)
    rgb_kernel, same_bias = warm_weights([kernel, bias], [np.zeros((3, 3, 3, 8)), np.zeros(8)])
    assert rgb_kernel.shape == (3, 3, 3, 8) and same_bias is bias
    patch = rng.random((3, 3, 3))
    luma = patch @ LUMA.astype(np.float64)
    np.testing.assert_allclose(
        np.einsum("hwc,hwcf->f", patch, rgb_kernel), np.einsum("hw,hwf->f", luma, kernel[:, :, 0]), rtol=1e-6
    )
    with pytest.raises(ValueError, match="weight 1 is"):
        warm_weights([kernel, bias], [np.zeros((3, 3, 3, 8)), np.zeros(4)], "old.keras")
    with pytest.raises(ValueError, match="2 weight arrays, this network has 1"):
        warm_weights([kernel, bias], [np.zeros((3, 3, 3, 8))], "old.keras")
