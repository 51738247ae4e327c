"""Seabed map (mlo.seabed): known answers, wrapper, dask, bad parameters, sim and real data."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from mlo.seabed import (
    SEABED_CLASSES,
    STATISTICS,
    class_area_km2,
    classify_tiles,
    seabed_at,
    seabed_map,
    tile_statistics,
)

SMOOTH, RIPPLED, ROUGH, NONE = (
    SEABED_CLASSES.index(c) for c in ("smooth", "rippled", "rough", "none")
)
PIXEL = 0.1


def _speckle(rng, shape, looks):
    return rng.gamma(looks, 1.0 / looks, size=shape)


def _ripples(rng, *, crest_deg, wavelength_m, shape=(300, 300), amplitude=0.6, looks=4.0):
    """Sinusoidal ripples (crests at ``crest_deg`` from along track) times Gamma speckle."""
    rows, cols = np.meshgrid(*(np.arange(n) * PIXEL for n in shape), indexing="ij")
    normal = np.radians(crest_deg + 90.0)
    phase = 2 * np.pi * (rows * np.cos(normal) + cols * np.sin(normal)) / wavelength_m
    return (1.0 + amplitude * np.sin(phase)) * _speckle(rng, shape, looks)


def _boulders(rng, shape=(300, 300), n=250, looks=4.0):
    """Random bright blobs, each followed in range by its shadow; image and MRF-like labels."""
    image = _speckle(rng, shape, looks)
    labels = np.ones(shape, dtype=np.uint8)
    rows, cols = np.meshgrid(*(np.arange(s) for s in shape), indexing="ij")
    for r0, c0, rad in zip(
        rng.integers(0, shape[0], n),
        rng.integers(0, shape[1], n),
        rng.uniform(1.5, 4, n),
        strict=True,
    ):
        blob = (rows - r0) ** 2 + (cols - c0) ** 2 <= rad**2
        shadow = (np.abs(rows - r0) <= rad) & (cols > c0 + rad) & (cols <= c0 + 4 * rad)
        image[shadow] *= 0.05
        image[blob] *= 8.0
        labels[shadow] = 0
        labels[blob] = 2
    return image, labels


def _stats(image, **kw):
    return tile_statistics(image, pixel_along_m=PIXEL, pixel_across_m=PIXEL, **kw)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("looks", [1.0, 2.0, 6.0])
def test_gamma_speckle_gives_its_shape_and_smooth(seed, looks):
    image = _speckle(np.random.default_rng(seed), (300, 300), looks)
    stats = _stats(image)
    assert stats["gamma_shape"] == pytest.approx(np.full((3, 3), looks), rel=0.12)
    assert stats["speckle_shape"] == pytest.approx(np.full((3, 3), looks), rel=0.15)
    assert np.all(stats["texture"] < 0.06)
    assert np.all(stats["anisotropy"] < 0.2) and np.all(stats["periodicity"] < 0.2)
    codes, complexity = classify_tiles(stats)
    assert np.all(codes == SMOOTH)
    assert np.all((complexity >= 0) & (complexity < 0.3))


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("crest_deg", [0.0, 35.0, 90.0, 150.0])
def test_sinusoidal_ripples_are_rippled_with_their_orientation(seed, crest_deg):
    image = _ripples(np.random.default_rng(seed), crest_deg=crest_deg, wavelength_m=0.9)
    stats = _stats(image)
    codes, complexity = classify_tiles(stats)
    assert np.all(codes == RIPPLED)
    error = (stats["orientation_deg"] - crest_deg + 90.0) % 180.0 - 90.0
    assert np.all(np.abs(error) < 5.0)
    assert stats["wavelength_m"] == pytest.approx(np.full((3, 3), 0.9), rel=0.1)
    assert np.all(complexity > 0.5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bright_blobs_with_shadows_are_rough(seed):
    image, labels = _boulders(np.random.default_rng(seed))
    stats = _stats(image, labels=labels)
    assert np.all(stats["texture"] > 0.25)
    assert np.all(stats["shadow_density"] > 5.0)
    assert np.all(stats["shadow_fraction"] > 0.05) and np.all(stats["highlight_fraction"] > 0.02)
    codes, complexity = classify_tiles(stats)
    assert np.all(codes == ROUGH)
    assert np.all(complexity > 0.6)
    # the texture alone says rough too, without labels
    assert np.all(classify_tiles(_stats(image))[0] == ROUGH)


def test_tiles_without_data_are_none():
    image = _speckle(np.random.default_rng(3), (300, 300), 2.0)
    image[:, :100] = np.nan  # first tile column: no data
    image[200:, 100:200] = 0.0  # zero is no data too
    stats = _stats(image)
    codes, complexity = classify_tiles(stats)
    assert np.all(codes[:, 0] == NONE) and codes[2, 1] == NONE
    assert np.all(np.isnan(complexity[codes == NONE]))
    assert np.all(codes[:, 2] == SMOOTH)
    assert stats["valid_fraction"][0, 0] == 0 and np.isnan(stats["gamma_shape"][0, 0])


def test_all_nan_image():
    stats = _stats(np.full((50, 40), np.nan))
    codes, _ = classify_tiles(stats)
    assert np.all(codes == NONE)


def _gr_leg(image_port, image_starboard, pixel=PIXEL):
    n_ping, n_col = image_port.shape
    return xr.Dataset(
        {"intensity": (("side", "ping", "ground_range"), np.stack([image_port, image_starboard]))},
        coords={
            "side": ["port", "starboard"],
            "ground_range": (np.arange(n_col) + 0.5) * pixel,
            "altitude": ("ping", np.full(n_ping, 5.0)),
        },
        attrs={"pixel_along_m": pixel, "pixel_across_m": pixel, "leg_id": "synthetic"},
    )


@pytest.fixture(scope="module")
def mixed_leg():
    rng = np.random.default_rng(7)
    port = _ripples(rng, crest_deg=30.0, wavelength_m=1.0, shape=(400, 250))
    starboard, labels_sb = _boulders(rng, shape=(400, 250), n=300)
    labels = np.stack([np.ones((400, 250), dtype=np.uint8), labels_sb])
    return _gr_leg(port.astype(np.float32), starboard.astype(np.float32)), labels


def test_wrapper_agrees_with_the_kernel(mixed_leg):
    gr, labels = mixed_leg
    smap = seabed_map(gr, labels=labels, tile_m=8.0)
    assert smap["seabed"].dims == ("side", "tile_ping", "tile_col")
    assert smap.sizes == {"side": 2, "tile_ping": 5, "tile_col": 4}  # 80 x 80 px tiles
    for k, side in enumerate(("port", "starboard")):
        stats = _stats(gr["intensity"].values[k], labels=labels[k], tile_m=8.0)
        codes, complexity = classify_tiles(stats)
        for name in STATISTICS:
            np.testing.assert_array_equal(smap[name].sel(side=side).values, stats[name])
        np.testing.assert_array_equal(smap["seabed"].sel(side=side).values, codes)
        np.testing.assert_array_equal(smap["complexity"].sel(side=side).values, complexity)
    full = smap.isel(tile_ping=slice(0, 4), tile_col=slice(0, 3))
    assert np.all(full["seabed"].sel(side="port") == RIPPLED)
    assert np.all(full["seabed"].sel(side="starboard") == ROUGH)
    assert smap["seabed"].attrs["flag_meanings"] == "none smooth rippled rough"
    assert smap.attrs["tile_m"] == 8.0 and smap.attrs["wavelength_band_m"] == [0.4, 2.5]
    assert smap.attrs["software_version"].startswith("mlo ")
    assert "seabed_map" in smap.attrs["provenance"]
    np.testing.assert_allclose(smap["ping_center"], [39.5, 119.5, 199.5, 279.5, 359.5])
    np.testing.assert_allclose(smap["ground_range_center"], [4.0, 12.0, 20.0, 24.5])


def test_chunked_and_unchunked_agree(mixed_leg):
    gr, labels = mixed_leg
    lab = xr.DataArray(labels, dims=("side", "ping", "ground_range"))
    eager = seabed_map(gr, labels=lab)
    lazy = seabed_map(gr.chunk({"ping": 64, "ground_range": 100}), labels=lab.chunk({"ping": 50}))
    assert hasattr(lazy["seabed"].data, "dask")
    xr.testing.assert_identical(eager.drop_attrs(), lazy.compute().drop_attrs())


def test_seabed_at_and_class_area(mixed_leg):
    gr, labels = mixed_leg
    smap = seabed_map(gr, labels=labels, tile_m=8.0)
    assert seabed_at(smap, "port", 10, 3.0)[0] == "rippled"
    name, value = seabed_at(smap, "starboard", 100.0, 10.0)
    assert name == "rough" and 0.5 < value <= 1.0
    names, values = seabed_at(smap, ["port", "starboard", "port"], [10, 10, 1e6], [3.0, 3.0, 3.0])
    assert names.tolist() == ["rippled", "rough", "none"] and np.isnan(values[2])
    assert seabed_at(smap, "port", -1, 3.0)[0] == "none"
    area = class_area_km2(smap)
    valid_km2 = np.isfinite(gr["intensity"].values).sum(axis=(1, 2)) * PIXEL**2 * 1e-6
    np.testing.assert_allclose(area.sel(side=["port", "starboard"]).sum("seabed"), valid_km2)
    np.testing.assert_allclose(
        area.sel(side="total"), area.sel(side=["port", "starboard"]).sum("side")
    )
    assert area.sel(side="port", seabed="rippled") > 0.9 * valid_km2[0]
    with pytest.raises(ValueError, match=r"side must be one of \['port', 'starboard'\]"):
        seabed_at(smap, "aft", 0, 0.0)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"tile_m": -1.0}, "tile_m must be a positive finite number"),
        ({"smooth_m": float("nan")}, "smooth_m must be a positive"),
        (
            {"wavelength_band_m": (2.0, 1.0)},
            r"wavelength_band_m must be \(lo, hi\) metres with 0 < lo < hi",
        ),
        ({"wavelength_band_m": 3.0}, "wavelength_band_m must be"),
        ({"min_shadow_px": 0}, "min_shadow_px must be an integer >= 1"),
        ({"ripple_anisotropy": 1.5}, r"ripple_anisotropy must be in \(0, 1\]"),
        ({"min_valid_fraction": 0.0}, "min_valid_fraction must be a positive"),
        ({"rough_texture": "high"}, "rough_texture must be a positive"),
    ],
)
def test_bad_parameters(mixed_leg, kw, match):
    gr, _ = mixed_leg
    with pytest.raises(ValueError, match=match):
        seabed_map(gr, **kw)


def test_bad_inputs(mixed_leg):
    gr, labels = mixed_leg
    with pytest.raises(ValueError, match="labels must have the intensity's dims"):
        seabed_map(gr, labels=labels[:, :10])
    with pytest.raises(ValueError, match="needs a ground-range leg"):
        seabed_map(gr.drop_attrs())
    with pytest.raises(ValueError, match="image must be 2-D"):
        tile_statistics(np.ones(10), pixel_along_m=0.1, pixel_across_m=0.1)
    with pytest.raises(ValueError, match="pixel_across_m must be a positive"):
        tile_statistics(np.ones((10, 10)), pixel_along_m=0.1, pixel_across_m=0.0)
    with pytest.raises(ValueError, match="labels shape"):
        tile_statistics(
            np.ones((10, 10)), pixel_along_m=0.1, pixel_across_m=0.1, labels=np.ones((9, 10))
        )


# --- simulated views (mlo.sim presets; not used to set any threshold) -----------------

_EXPECTED = {
    "flat": "smooth",
    "sand": "smooth",
    "mud": "smooth",
    "ripples": "rippled",
    "rocky": "rough",
}


@pytest.mark.parametrize("seed", [11, 12])
@pytest.mark.parametrize("preset", sorted(_EXPECTED))
def test_simulated_presets(preset, seed):
    from mlo.sim import simulate_view

    obj = {"class": "sphere", "subtype": "mine", "params": {"radius_m": 0.25, "burial_m": 0.0}}
    view = simulate_view(
        obj,
        altitude_m=8.0,
        ground_range_m=22.0,
        aspect_deg=0.0,
        seabed=preset,
        pixel_m=PIXEL,
        rng=np.random.default_rng(seed),
        extent_m=(20.0, 20.0),
    )
    stats = _stats(view.snippet)
    codes, _ = classify_tiles(stats)
    # tiles that hold the object's true highlight or shadow are not seabed
    touched = view.true_shadow_mask | view.true_highlight_mask
    n_tp, n_tc = codes.shape
    padded = np.zeros((n_tp * 100, n_tc * 100), dtype=bool)
    padded[: touched.shape[0], : touched.shape[1]] = touched
    seabed_tiles = ~padded.reshape(n_tp, 100, n_tc, 100).any(axis=(1, 3))
    expected = SEABED_CLASSES.index(_EXPECTED[preset])
    assert np.all(codes[seabed_tiles] == expected), (preset, codes)


# --- real data -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def scotsman_map(request):
    from tests.conftest import SHARED_DATA

    path = SHARED_DATA / "scotsman" / "scotsman-iver2.xtf"
    if not path.exists():
        pytest.skip(f"real data not available: {path} is absent (see ../shared/data/README.md)")
    from mlo.detect import detect
    from mlo.io import NavigationRepairWarning, open_xtf
    from mlo.preprocess import preprocess

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NavigationRepairWarning)
        gr = preprocess(open_xtf(path)).load()
    labels = detect(gr).labels
    return gr, seabed_map(gr, labels=labels)


@pytest.mark.realdata
def test_scotsman_wreck_is_rough_and_open_seabed_is_not(scotsman_map):
    gr, smap = scotsman_map
    pixel = gr.attrs["pixel_across_m"]
    # the OpenSidescan pick of the wreck: starboard, sample 138, ping 281
    assert seabed_at(smap, "starboard", 281, (138 + 0.5) * pixel)[0] == "rough"
    area = class_area_km2(smap)
    assert area.sel(side="starboard", seabed="rough") > 1.5 * area.sel(side="port", seabed="rough")
    # port, away from the nadir band (water column left in the recorded-altitude image):
    # the open sand is mostly not rough (one short far-range tile holds a bright
    # linear mark), its complexity low
    port = smap.sel(side="port").where(smap["ground_range_start"] >= 9.0, drop=True)
    pixels = port["valid_pixels"].where(port["seabed"] != NONE, 0.0)
    rough_share = float(pixels.where(port["seabed"] == ROUGH, 0.0).sum() / pixels.sum())
    assert rough_share < 0.15
    assert float(port["complexity"].median()) < 0.3


@pytest.mark.realdata
def test_sdvd_tiles_get_a_class(sdvd_dir):
    from PIL import Image

    files = sorted(Path(sdvd_dir, "images").glob("*.png"))
    assert len(files) == 46
    counts = np.zeros(len(SEABED_CLASSES), dtype=int)
    for path in files:
        image = np.asarray(Image.open(path).convert("L"), dtype=np.float64)
        # no geometry: 0.04 m pixels assumed (the 1.8 m effigy spans ~45 px in the masks);
        # 5.12 m tiles cut each 256 x 256 image into 2 x 2
        stats = tile_statistics(image, pixel_along_m=0.04, pixel_across_m=0.04, tile_m=5.12)
        codes, complexity = classify_tiles(stats)
        assert codes.shape == (2, 2)
        assert np.all(np.isfinite(complexity[codes != NONE]))
        counts += np.bincount(codes.ravel(), minlength=len(SEABED_CLASSES))
    smooth, rough = counts[SMOOTH], counts[ROUGH]
    assert smooth > 0.6 * counts.sum() and rough > 0  # river sand, with debris and edges


def test_the_context_of_a_contact_is_the_seabed_around_its_own_tile():
    """A mine's own tile looks rough; the tiles around it say what it lies on."""
    from mlo.seabed import seabed_context

    rng = np.random.default_rng(21)
    img = _speckle(rng, (400, 400), 6.0)
    img[195:205, 195:215] = 30.0  # a bright highlight ...
    img[195:205, 215:245] = 0.02  # ... and its shadow, in one tile
    gr = _gr_leg(img.astype(np.float32), img.astype(np.float32))
    smap = seabed_map(gr, tile_m=8.0)
    own_name, own_cplx = seabed_at(smap, "port", 200.0, 21.0)
    names, cplx = seabed_context(smap, ["port"], [200.0], [21.0])
    assert own_name == "rough" and names[0] == "smooth" and cplx[0] < own_cplx
    rough = _boulders(rng, shape=(400, 400), n=700)[0].astype(np.float32)
    smap = seabed_map(_gr_leg(rough, rough), tile_m=8.0)
    names, _ = seabed_context(smap, ["starboard"] * 2, [200.0, 10.0], [21.0, 39.0])
    assert list(names) == ["rough", "rough"]
    with pytest.raises(ValueError, match="radius_tiles"):
        seabed_context(smap, ["port"], [0.0], [0.0], radius_tiles=0)
