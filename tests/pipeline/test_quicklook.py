import argparse

import numpy as np
import pytest
from matplotlib.image import imread

from mlo.io import NavigationRepairWarning, write_xtf
from mlo.preprocess import to_ground_range
from pipeline.cli import main
from pipeline.commands import quicklook
from tests.mlo.test_preprocess import synthetic_leg

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _run(argv):
    parser = argparse.ArgumentParser(prog="mlo quicklook")
    quicklook.add_arguments(parser)
    return quicklook.run(parser.parse_args([str(a) for a in argv]))


def test_quicklook_writes_a_png_of_a_synthetic_leg(tmp_path, capsys):
    leg = synthetic_leg(0, n_ping=120)
    xtf = write_xtf(leg, tmp_path / "leg.xtf")
    out = tmp_path / "figs" / "leg.png"
    assert _run([xtf, "--out", out, "--dpi", 50]) == 0
    assert out.read_bytes()[:8] == PNG_MAGIC
    image = imread(out)
    assert image.shape == (400, 650, 4)  # 13 x 8 inches at 50 dpi
    assert np.ptp(image[..., :3]) > 0.5  # not a blank canvas
    assert f"wrote {out}" in capsys.readouterr().out


def test_waterfall_mirrors_port_so_nadir_is_in_the_middle():
    leg = synthetic_leg(1, n_ping=10, intensity=np.ones((2, 10, 400)))
    gr = to_ground_range(leg, pixel_size_m=0.5)
    values = gr["intensity"].values.copy()
    values[0, :, -1] = 7.0  # port, far range
    values[1, :, -1] = 9.0  # starboard, far range
    gr["intensity"] = (gr["intensity"].dims, values)
    image = quicklook._waterfall(gr)
    assert image.shape == (10, 2 * gr.sizes["ground_range"])
    assert np.all(image[:, 0] == 7.0) and np.all(image[:, -1] == 9.0)


def test_bad_percentiles():
    gr = to_ground_range(synthetic_leg(2, n_ping=10))
    with pytest.raises(ValueError, match="percentiles must satisfy"):
        quicklook.quicklook_figure(gr, percentiles=(50.0, 10.0))


@pytest.mark.realdata
def test_quicklook_of_the_real_leg(scotsman_xtf, tmp_path):
    out = tmp_path / "scotsman.png"
    with pytest.warns(NavigationRepairWarning):
        assert _run([scotsman_xtf, "--out", out, "--dpi", 40]) == 0
    assert out.read_bytes()[:8] == PNG_MAGIC
    assert imread(out).shape == (320, 520, 4)


def test_cli_quicklook_reports_a_file_that_is_not_xtf(tmp_path, capsys):
    bogus = tmp_path / "notes.xtf"
    bogus.write_text("not a sonar file")
    assert main(["quicklook", str(bogus), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "mlo quicklook: error:" in err and str(bogus) in err
    assert not (tmp_path / "x.png").exists()


def test_quicklook_seabed_overlay_writes_a_png_and_reports_classes(tmp_path, capsys):
    leg = synthetic_leg(0, n_ping=120)
    xtf = write_xtf(leg, tmp_path / "leg.xtf")
    out = tmp_path / "seabed.png"
    assert _run([xtf, "--out", out, "--dpi", 50, "--seabed", "--seabed-tile", 5]) == 0
    assert out.read_bytes()[:8] == PNG_MAGIC
    assert imread(out).shape == (400, 650, 4)
    printed = capsys.readouterr().out
    assert "seabed none=" in printed and "smooth=" in printed and "rough=" in printed


def test_seabed_overlay_draws_every_tile_with_a_legend():
    from matplotlib.collections import QuadMesh

    from mlo.seabed import seabed_map

    gr = to_ground_range(synthetic_leg(3, n_ping=200), pixel_size_m=0.2)
    smap = seabed_map(gr, tile_m=5.0)
    fig = quicklook.quicklook_figure(gr, seabed=smap)
    ax = fig.axes[0]
    meshes = [c for c in ax.collections if isinstance(c, QuadMesh)]
    assert len(meshes) == 2  # port and starboard
    n_tiles = smap.sizes["tile_ping"] * smap.sizes["tile_col"]
    assert all(m.get_array().size == n_tiles for m in meshes)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert [label.split()[0] for label in labels] == ["smooth", "rippled", "rough"]
    assert all(label.endswith("%") for label in labels)
    # port is mirrored: its mesh spans negative ground range, starboard's positive
    xs = [m.get_coordinates()[..., 0] for m in meshes]
    assert xs[0].max() <= 0 < xs[1].max()


def test_bad_seabed_alpha():
    gr = to_ground_range(synthetic_leg(2, n_ping=10))
    with pytest.raises(ValueError, match=r"seabed_alpha must be in \(0, 1\]"):
        quicklook.quicklook_figure(gr, seabed_alpha=0.0)


@pytest.mark.realdata
def test_quicklook_seabed_of_the_real_leg(scotsman_xtf, tmp_path, capsys):
    out = tmp_path / "scotsman-seabed.png"
    with pytest.warns(NavigationRepairWarning):
        assert _run([scotsman_xtf, "--out", out, "--dpi", 40, "--seabed"]) == 0
    assert imread(out).shape == (320, 520, 4)
    assert "rough=" in capsys.readouterr().out
