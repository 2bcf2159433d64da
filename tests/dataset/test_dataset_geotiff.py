"""A survey coloured from a GeoTIFF orthophoto (`build --colour-from`): the georeference is read as
GeoTIFF defines it, each point takes the colour of the pixel it lies on, points off the photo or on
its no-data are dropped, and on the real airborne survey the colours line up with its LAS classes.

The expected pixels are computed here from the tags' definitions (tiepoint + scale, pixel-is-area
or pixel-is-point), not with the module's own transform.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image, TiffImagePlugin, TiffTags

from tools.dataset.__main__ import main
from tools.dataset.geotiff import colour_from_ortho, read_georef
from tools.dataset.survey import PointCloud, load_survey

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
DETECTREE = SHARED / "data" / "real" / "detectree"

X0, Y0, SX, SY = 1000.0, 2000.0, 0.5, 0.25  # the test photo's left/top edge and pixel size, m
W, H = 20, 10


def write_geotiff(
    path: Path,
    pixels: np.ndarray,
    *,
    pixel_is_point: bool = False,
    nodata: str | None = None,
    georef: bool = True,
) -> Path:
    """An 8-bit RGB GeoTIFF whose pixel (0, 0) has its top-left corner at (X0, Y0)."""
    info = TiffImagePlugin.ImageFileDirectory_v2()
    if georef:
        tie_x, tie_y = (X0 + SX / 2, Y0 - SY / 2) if pixel_is_point else (X0, Y0)  # the tied point
        info[33550] = (SX, SY, 0.0)
        info.tagtype[33550] = TiffTags.DOUBLE
        info[33922] = (0.0, 0.0, 0.0, tie_x, tie_y, 0.0)
        info.tagtype[33922] = TiffTags.DOUBLE
        # GeoKey directory: version 1.1.0, 2 keys: GTModelType = projected, GTRasterType
        info[34735] = (1, 1, 0, 2, 1024, 0, 1, 1, 1025, 0, 1, 2 if pixel_is_point else 1)
        info.tagtype[34735] = TiffTags.SHORT
    if nodata is not None:
        info[42113] = nodata
        info.tagtype[42113] = TiffTags.ASCII
    Image.fromarray(pixels, "RGB").save(path, tiffinfo=info)
    return path


def coded_pixels() -> np.ndarray:
    """Every pixel a different colour: red = 10 * column, green = 20 * row, blue = 77."""
    rows, cols = np.mgrid[0:H, 0:W]
    return np.dstack([10 * cols, 20 * rows, np.full_like(cols, 77)]).astype(np.uint8)


def centre_points(cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Map coordinates of pixel centres, from the definition: x = X0 + (c + 1/2) sx, y = Y0 - (r + 1/2) sy."""
    x = X0 + (cols + 0.5) * SX
    y = Y0 - (rows + 0.5) * SY
    return np.column_stack([x, y, np.full(len(x), 5.0)])


@pytest.mark.parametrize("pixel_is_point", [False, True])
def test_georeference_is_the_raster_corner(tmp_path: Path, pixel_is_point: bool) -> None:
    path = write_geotiff(tmp_path / "o.tif", coded_pixels(), pixel_is_point=pixel_is_point)
    ref = read_georef(path)
    assert (ref.x0, ref.y0, ref.sx, ref.sy) == pytest.approx((X0, Y0, SX, SY))
    assert ref.bounds_m(W, H) == pytest.approx((X0, Y0 - H * SY, X0 + W * SX, Y0))


def test_each_point_takes_the_colour_of_its_pixel_and_points_off_the_photo_go(tmp_path: Path) -> None:
    path = write_geotiff(tmp_path / "o.tif", coded_pixels())
    rng = np.random.default_rng(0)
    cols, rows = rng.integers(0, W, 200), rng.integers(0, H, 200)
    on = centre_points(cols, rows)
    off = np.array([[X0 - 1.0, Y0 - 1.0, 0.0], [X0 + W * SX + 0.1, Y0 - 1.0, 0.0], [X0 + 1.0, Y0 + 0.2, 0.0]])
    xyz = np.vstack([on[:100], off, on[100:]])
    cls = np.arange(len(xyz), dtype=np.int16)
    out = colour_from_ortho(PointCloud(xyz, classification=cls), path)
    assert len(out.xyz) == 200 and not np.isin([100, 101, 102], out.classification).any()
    np.testing.assert_array_equal(out.xyz, np.vstack([on[:100], on[100:]]))
    want = np.column_stack([10 * cols, 20 * rows, np.full(200, 77)]) / 255.0
    np.testing.assert_allclose(out.rgb, want, atol=1e-5)
    # between two pixel centres the colour is their mean (bilinear, not nearest)
    mid = centre_points(np.array([3.0]), np.array([4.0])) + np.array([SX / 2, 0.0, 0.0])
    many = np.vstack([mid, on])
    got = colour_from_ortho(PointCloud(many), path).rgb[0]
    np.testing.assert_allclose(got, [35 / 255, 80 / 255, 77 / 255], atol=1e-5)


def test_no_data_pixels_colour_nothing(tmp_path: Path) -> None:
    pixels = coded_pixels()
    pixels[:, :5] = 0  # the first five columns are the photo's no-data
    path = write_geotiff(tmp_path / "o.tif", pixels, nodata="0")
    cols, rows = np.repeat(np.arange(W), H), np.tile(np.arange(H), W)
    out = colour_from_ortho(PointCloud(centre_points(cols, rows)), path)
    assert len(out.xyz) == (W - 5) * H
    assert out.xyz[:, 0].min() == pytest.approx(X0 + 5.5 * SX)


def test_bad_photos_are_clear_errors(tmp_path: Path) -> None:
    pts = PointCloud(centre_points(np.arange(W), np.zeros(W)))
    with pytest.raises(ValueError, match="no such orthophoto"):
        read_georef(tmp_path / "missing.tif")
    plain = write_geotiff(tmp_path / "plain.tif", coded_pixels(), georef=False)
    with pytest.raises(ValueError, match="no GeoTIFF georeference"):
        colour_from_ortho(pts, plain)
    (tmp_path / "junk.tif").write_bytes(b"not a tiff at all")
    with pytest.raises(ValueError, match="not a readable TIFF"):
        read_georef(tmp_path / "junk.tif")
    far = PointCloud(pts.xyz + np.array([5000.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match=r"only 0 survey points lie on the orthophoto \(it covers x 1000.0"):
        colour_from_ortho(far, write_geotiff(tmp_path / "o.tif", coded_pixels()))


def test_build_with_a_missing_photo_is_one_line_and_writes_nothing(tmp_path: Path, capsys) -> None:
    survey = tmp_path / "s.laz"
    survey.write_bytes(b"")
    args = ["build", str(survey), "--colour-from", str(tmp_path / "none.tif"), "--out", str(tmp_path / "o")]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "none.tif: no such orthophoto" in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.shared("data/real/detectree")
def test_real_survey_colours_line_up_with_its_classes() -> None:
    """detectree's airborne LiDAR (no RGB) coloured from its orthophoto: vegetation points (class 5)
    come out greener than building points (class 6), as they are; moved 20 m, the colours belong to
    other ground and the difference is gone. Measured: excess green 2G-R-B 0.128 vs -0.006 (0.134
    apart), moved 20 m east: 0.099 vs 0.118."""
    cloud = load_survey(DETECTREE / "lidar.laz")
    ortho = DETECTREE / "ortho.tif"

    def green_gap(c: PointCloud) -> float:
        out = colour_from_ortho(c, ortho)
        exg = 2 * out.rgb[:, 1] - out.rgb[:, 0] - out.rgb[:, 2]
        return float(exg[out.classification == 5].mean() - exg[out.classification == 6].mean())

    out = colour_from_ortho(cloud, ortho)
    assert 0.9 * len(cloud.xyz) < len(out.xyz) < len(cloud.xyz)  # the photo covers most, not all of it
    assert out.rgb.shape == (len(out.xyz), 3) and out.rgb.min() >= 0.0 and out.rgb.max() <= 1.0
    assert green_gap(cloud) > 0.1
    moved = PointCloud(cloud.xyz + np.array([20.0, 0.0, 0.0]), classification=cloud.classification)
    assert green_gap(moved) < 0.03


def test_reading_a_geotiff_prints_no_opencv_tag_warnings(tmp_path: Path, capfd) -> None:
    """OpenCV warns about every GeoTIFF tag it does not know (a screenful per photo in a build's
    output); reading the pixels keeps it quiet and restores OpenCV's log level afterwards."""
    import cv2

    from tools.dataset.ortho import read_rgb

    path = write_geotiff(tmp_path / "o.tif", coded_pixels())
    before = cv2.utils.logging.getLogLevel()
    rgb = read_rgb(path)
    assert rgb.shape == (H, W, 3) and cv2.utils.logging.getLogLevel() == before
    assert "TIFF" not in capfd.readouterr().err
