"""CLI fit and finish (issue #20 item 7): warnings, counts, picture convention, defaults."""

from __future__ import annotations

import argparse
import json
import warnings

import numpy as np
import pytest

from mlo.errors import NavigationRepairWarning
from mlo.io import write_xtf
from pipeline.cli import WarningPrinter, main
from pipeline.commands import detect, quicklook, score
from tests.mlo.test_preprocess import synthetic_leg


def _bad_nav_xtf(tmp_path, n_ping=60):
    leg = synthetic_leg(3, n_ping=n_ping)
    leg = leg.assign_coords(lat=("ping", np.r_[0.0, leg["lat"].values[1:]]))
    leg = leg.assign_coords(lon=("ping", np.r_[0.0, leg["lon"].values[1:]]))
    return write_xtf(leg, tmp_path / "nav.xtf")


def test_warning_printer_one_clean_line_each_once(capsys):
    other = []
    show = WarningPrinter("detect", lambda *a: other.append(a))
    for _ in range(2):
        show(NavigationRepairWarning("nav  repaired\n here"), NavigationRepairWarning, "f.py", 1)
    show(UserWarning("not ours"), UserWarning, "g.py", 2)
    assert capsys.readouterr().err == "mlo detect: warning: nav repaired here\n"
    assert len(other) == 1 and other[0][1] is UserWarning


@pytest.mark.filterwarnings("default::mlo.errors.MLOWarning")
def test_quicklook_prints_the_navigation_warning_as_one_line(tmp_path, capsys):
    xtf = _bad_nav_xtf(tmp_path)
    assert main(["quicklook", str(xtf), "--out", str(tmp_path / "q.png"), "--dpi", "30"]) == 0
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "navigation" in line]
    assert len(lines) == 1
    assert lines[0].startswith("mlo quicklook: warning: ") and str(xtf) in lines[0]
    assert "NavigationRepairWarning" not in err and ".py:" not in err


def test_main_restores_showwarning(tmp_path):
    before = warnings.showwarning
    main(["quicklook", str(tmp_path / "missing.xtf"), "--out", str(tmp_path / "x.png")])
    assert warnings.showwarning is before


@pytest.mark.filterwarnings("error")
def test_run_prints_a_leg_warning_once(tmp_path, capsys):
    xtf = _bad_nav_xtf(tmp_path, n_ping=120)
    out = tmp_path / "out"
    argv = ["run", str(xtf), "--out", str(out), "--scheduler", "synchronous", "--no-cache"]
    main(argv)
    captured = capsys.readouterr()
    terminal = captured.out + captured.err
    assert terminal.count("navigation missing") == 1
    assert "warning nav: " in captured.out
    (warning,) = json.loads((out / "summary.json").read_text())["warnings"]
    assert "navigation missing" in warning["message"]


def _gr_with_a_bright_spot(side, ping, ground_m):
    from mlo.preprocess import to_ground_range

    leg = synthetic_leg(1, n_ping=40, intensity=np.ones((2, 40, 400)))
    gr = to_ground_range(leg, pixel_size_m=0.5)
    values = np.ones_like(gr["intensity"].values)
    k = int(np.argmin(np.abs(gr["ground_range"].values - ground_m)))
    values[{"port": 0, "starboard": 1}[side], ping, k] = 1e6
    gr["intensity"] = (gr["intensity"].dims, values)
    return gr.assign_attrs(leg_id="spot")


def _bright_spot_axes_fraction(ax):
    """Where the brightest pixel of the axes' image is, in axes fractions (0, 0 lower left)."""
    image = ax.images[0]
    data = np.asarray(image.get_array(), dtype=np.float64)
    row, col = np.unravel_index(np.nanargmax(data), data.shape)
    left, right, bottom, top = image.get_extent()
    n_row, n_col = data.shape
    x = left + (col + 0.5) * (right - left) / n_col
    y = top + (row + 0.5) * (bottom - top) / n_row  # origin="upper": row 0 at ``top``
    assert image.origin == "upper"
    point = ax.transAxes.inverted().transform(ax.transData.transform((x, y)))
    return x, y, point


@pytest.mark.parametrize("figure", ["quicklook", "detect"])
@pytest.mark.parametrize(("side", "ping"), [("port", 3), ("starboard", 3), ("port", 36)])
def test_picture_convention_ping_0_on_top_port_on_the_left(figure, side, ping):
    gr = _gr_with_a_bright_spot(side, ping, ground_m=20.0)
    if figure == "quicklook":
        fig = quicklook.quicklook_figure(gr)
    else:
        fig = detect.contacts_figure(gr, [], title="spot")
    ax = fig.axes[0]
    x, y, (fx, fy) = _bright_spot_axes_fraction(ax)
    along = float(gr.attrs["pixel_along_m"])
    assert x == pytest.approx(20.0 if side == "starboard" else -20.0, abs=0.5)
    assert y == pytest.approx(ping * along, abs=along)
    assert (fx > 0.5) == (side == "starboard")  # port left of the centre line
    assert (fy > 0.5) == (ping < 20)  # ping 0 at the top, time running down
    lo, hi = ax.get_ylim()
    assert lo > hi  # the y axis runs down


def test_detect_picture_has_a_legend():
    fig = detect.contacts_figure(_gr_with_a_bright_spot("port", 3, 20.0), [], title="spot")
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["highlight outline", "shadow outline", "contact kept", "flagged false alarm"]


def test_detect_counts_what_its_files_hold():
    assert detect._count_line(17, 9) == "17 contacts (9 kept, 8 flagged as false alarms)"


@pytest.mark.parametrize("module", [quicklook, detect])
def test_altitude_defaults_to_recorded_everywhere(module, tmp_path):
    from pipeline.config import PipelineConfig

    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    args = parser.parse_args([str(tmp_path / "x.xtf"), "--out", str(tmp_path / "o")])
    if module is detect:
        assert detect.stage_kwargs(args)["preprocess"]["altitude"] == "recorded"
    else:
        assert args.altitude == "recorded"
    assert PipelineConfig().preprocess.altitude == "recorded"


def test_overlap_warning_far_truth():
    truth = np.array([[-70.0, 42.0], [-70.001, 42.0]])
    near = truth + 1e-5
    far = truth + np.array([0.28, 0.0])  # about 23 km east
    assert score.overlap_warning(truth, near, gate_m=5.0) is None
    message = score.overlap_warning(truth, far, gate_m=5.0)
    assert "do not overlap" in message and "23." in message and "km" in message
    assert score.overlap_warning(truth, np.empty((0, 2)), gate_m=5.0) is None


@pytest.mark.filterwarnings("default::mlo.errors.MLOWarning")
def test_score_warns_once_when_the_truth_is_elsewhere(tmp_path, capsys):
    truth = {
        "crs": "EPSG:32619",
        "area_km2": 0.01,
        "objects": [{"id": "o1", "class": "cylinder", "lon": -70.0, "lat": 42.0}],
    }
    (tmp_path / "truth.json").write_text(json.dumps(truth))
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    cols = "target_id,lat,lon,decision,bel_cylinder,bel_sphere,bel_cone,bel_clutter,n_views"
    (run_dir / "targets.csv").write_text(f"{cols}\nt1,42.0,-69.72,cylinder,0.9,0,0,0,1\n")
    contact_cols = (
        "contact_id,target_id,leg,lat,lon,decision,bel_cylinder,bel_sphere,bel_cone,bel_clutter"
    )
    (run_dir / "contacts.csv").write_text(
        f"{contact_cols}\nc1,t1,leg_00,42.0,-69.72,cylinder,0.9,0,0,0\n"
    )
    assert main(["score", str(tmp_path / "truth.json"), str(run_dir)]) == 0
    err = capsys.readouterr().err
    assert err.count("do not overlap") == 1
    assert err.startswith("mlo score: warning: the targets and the truth do not overlap")


def test_the_outputs_line_counts_the_snippets():
    from pipeline.commands.run import outputs_line

    names = ["targets.csv", "snippets/T0002_a.png", "mosaic/leg_00.tif", "snippets/T0001_b.png"]
    assert outputs_line(names) == (
        "mosaic/leg_00.tif, targets.csv, snippets/ (2 files), summary.json"
    )
    assert outputs_line([]) == "summary.json"
