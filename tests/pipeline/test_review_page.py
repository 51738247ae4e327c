"""The review page (review.html) and its snippets, read back as a person's tools would.

A small simulated survey (two 36 m legs over three objects, mlo.sim) is run once for
real (run_survey, synchronous); the page is parsed with the standard library's
html.parser, its pictures decoded with Pillow, the snippets and the KML read back.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import os
import stat
import xml.etree.ElementTree as ET
from html.parser import HTMLParser

import pandas as pd
import pytest
from PIL import Image

from mlo.errors import NavigationRepairWarning
from pipeline.config import PipelineConfig
from pipeline.graph import run_survey
from pipeline.review_page import (
    SNIPPET_DIR,
    decision_reasons,
    mine_belief,
    snippet_file_name,
)
from tests.conftest import small_survey_spec

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class _Page(HTMLParser):
    """Tags of a page: sections of targets, their view images, every src and href."""

    def __init__(self) -> None:
        super().__init__()
        self.sections: list[dict] = []
        self.links: list[str] = []
        self.images: list[str] = []
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        for key in ("src", "href"):
            if attrs.get(key) is not None:
                self.links.append(attrs[key])
        if tag == "section" and "data-target-id" in attrs:
            self.sections.append({"id": attrs["data-target-id"], "snippets": [], "reasons": []})
        if tag in ("img", "image") and attrs.get("src", attrs.get("href", "")).startswith("data:"):
            self.images.append(attrs.get("src") or attrs["href"])
        if tag == "img" and "snippet" in (attrs.get("class") or "").split():
            self.sections[-1]["snippets"].append(attrs["src"])

    def handle_data(self, data):
        self.text.append(data)


def _parse(path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    return page


def _png(uri: str) -> Image.Image:
    head, _, data = uri.partition(",")
    assert head == "data:image/png;base64"
    raw = base64.b64decode(data, validate=True)
    assert raw[:8] == PNG_SIGNATURE
    image = Image.open(io.BytesIO(raw))
    image.load()
    return image


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    from mlo.sim.simulate import simulate_survey

    folder = tmp_path_factory.mktemp("review")
    spec = small_survey_spec()
    legs = simulate_survey(spec, folder / "legs").paths
    out = folder / "out"
    summary = run_survey(legs, out, scheduler="synchronous")
    assert summary.n_failed == 0 and summary.n_targets > 0
    return legs, out


def _expected_modes() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask  # 0o644 under the usual umask 022


def test_one_section_per_target_by_mine_belief_with_a_picture_per_view(survey):
    _, out = survey
    targets = pd.read_csv(out / "targets.csv", keep_default_na=False, na_values=[""])
    page = _parse(out / "review.html")
    order = sorted(range(len(targets)), key=lambda i: (-mine_belief(targets.iloc[i]), i))
    assert [s["id"] for s in page.sections] == list(targets["target_id"].iloc[order])
    for section in page.sections:
        row = targets[targets["target_id"] == section["id"]].iloc[0]
        assert len(section["snippets"]) == row["n_views"]
    assert page.images  # the overview and the views
    for uri in page.images:
        image = _png(uri)
        assert image.width > 10 and image.height > 10
    for link in page.links:  # self-contained: no address outside the page
        assert link.startswith(("data:", "#")), link
    text = " ".join(page.text)
    assert "decision:" in text and "cylinder" in text and "clutter" in text  # the legend


def test_snippets_are_written_world_readable_and_hashed(survey):
    _, out = survey
    contacts = pd.read_csv(out / "contacts.csv", keep_default_na=False, na_values=[""])
    targets = pd.read_csv(out / "targets.csv", keep_default_na=False, na_values=[""])
    on_disk = sorted(p.name for p in (out / SNIPPET_DIR).iterdir())
    views = contacts[contacts["target_id"].notna()]
    assert on_disk == sorted(
        snippet_file_name(t, c)
        for t, c in zip(views["target_id"], views["contact_id"], strict=True)
    )
    assert len(on_disk) == targets["n_views"].sum()
    summary = json.loads((out / "summary.json").read_text())
    for name in on_disk:
        path = out / SNIPPET_DIR / name
        assert stat.S_IMODE(path.stat().st_mode) == _expected_modes()
        assert path.read_bytes()[:8] == PNG_SIGNATURE
        Image.open(path).load()
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        assert summary["outputs"][f"{SNIPPET_DIR}/{name}"] == digest
    assert stat.S_IMODE((out / "review.html").stat().st_mode) == _expected_modes()
    assert "review.html" in summary["outputs"]


def test_kml_balloons_show_an_existing_snippet(survey):
    _, out = survey
    root = ET.parse(out / "targets.kml").getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    placemarks = root.findall(".//k:Placemark", ns)
    assert placemarks
    for placemark in placemarks:
        description = placemark.find("k:description", ns).text
        src = description.split('src="', 1)[1].split('"', 1)[0]
        assert src.startswith(f"{SNIPPET_DIR}/") and (out / src).is_file()


def test_the_cap_leaves_targets_out_and_removes_their_snippets(survey, tmp_path):
    legs, out = survey
    capped = tmp_path / "capped"
    run_survey(legs, capped, scheduler="synchronous", cache_dir=out / ".cache")
    n_before = len(list((capped / SNIPPET_DIR).iterdir()))
    config = PipelineConfig().replace(report={"review_max_targets": 1})
    run_survey(legs, capped, config, scheduler="synchronous", cache_dir=out / ".cache")
    page = _parse(capped / "review.html")
    targets = pd.read_csv(capped / "targets.csv")
    assert len(page.sections) == 1
    assert f"{len(targets) - 1} more target" in " ".join(page.text)
    n_views = int(targets.loc[targets["target_id"] == page.sections[0]["id"], "n_views"].item())
    assert len(list((capped / SNIPPET_DIR).iterdir())) == n_views < n_before
    summary = json.loads((capped / "summary.json").read_text())
    assert sum(n.startswith(f"{SNIPPET_DIR}/") for n in summary["outputs"]) == n_views
    # [report] review off: neither the page nor snippets (the old ones are removed)
    off = PipelineConfig().replace(report={"review": False})
    run_survey(legs, capped, off, scheduler="synchronous", cache_dir=out / ".cache")
    assert not (capped / "review.html").exists() and not (capped / SNIPPET_DIR).exists()


# ----------------------------------------------------------------------------- reasons


def _view(**kw):
    row = {
        "contact_id": "L-p0001",
        "leg": "L",
        "decision": "cone",
        "false_alarm": "",
        "error": "",
        "cylinder_omega_final": 0.1,
        "sphere_omega_final": 0.5,
        "cone_omega_final": 0.9,
        "cone_hausdorff_m": 0.12,
        "seabed": "smooth",
        "seabed_complexity": 0.2,
    }
    row.update(kw)
    return row


def test_a_low_target_called_a_mine_by_its_view_is_said_to_be_clutter_by_its_height():
    row = {"decision": "clutter", "bel_clutter": 0.99, "visible_height_m": 0.15}
    reasons = decision_reasons(row, [_view()], min_height_m=0.3, height_ramp_m=0.05)
    assert reasons[0] == "decided clutter with belief 0.990 (mine classes' belief 0.000)"
    low = [r for r in reasons if "min_height_m" in r]
    assert low == [
        "visible height 0.15 m is below [fuse] min_height_m 0.30 m: the low-height evidence "
        "fully supports clutter and turned the views' mine call (1 cone) into clutter"
    ]
    assert any(r.startswith("best shape fit cone (omega_final 0.90") for r in reasons)
    assert any("ahead of sphere (0.50) by 0.40" in r for r in reasons)
    assert all(";" not in r for r in reasons)


def test_height_evidence_partly_off_and_absent():
    partly = decision_reasons(
        {"decision": "cone", "visible_height_m": 0.27}, [_view()], min_height_m=0.3
    )
    assert any("partly supports clutter" in r for r in partly)
    tall = decision_reasons({"decision": "cone", "visible_height_m": 0.5}, [_view()])
    assert any("at or above [fuse] min_height_m 0.30 m: no low-height evidence" in r for r in tall)
    off = decision_reasons(
        {"decision": "cone", "visible_height_m": 0.1}, [_view()], min_height_m=None
    )
    assert "visible height 0.10 m ([fuse] min_height_m off)" in off


def test_joint_fit_skipped_fitted_and_failed_are_said():
    skipped = decision_reasons(
        {"decision": "cone", "joint_fit": "skipped: views from one aspect"}, []
    )
    assert "joint fit skipped (views from one aspect)" in skipped
    not_applicable = decision_reasons(
        {
            "decision": "clutter",
            "joint_fit": "skipped: decision clutter: it only tells a cylinder from a cone",
        },
        [],
    )
    assert not any("joint fit" in r for r in not_applicable)
    fitted = decision_reasons(
        {"decision": "cylinder", "joint_fit": "fitted", "joint_cylinder_margin_m": 0.08}, []
    )
    assert "joint multi-view fit done (cylinder margin +0.080 m)" in fitted
    failed = decision_reasons({"decision": "cone", "joint_fit": "error: ValueError: x"}, [])
    assert "joint fit failed (ValueError: x)" in failed


def test_false_alarm_truncation_conflict_seabed_and_evidence_columns():
    flagged = decision_reasons(
        {"decision": "clutter"}, [_view(decision="clutter", false_alarm="too large; very")]
    )
    assert (
        "its only view was flagged as a false alarm by extraction and not classified, "
        "which supports clutter (too large, very)" in flagged
    )
    views = [
        _view(contact_id="a", leg="A", shadow_height_m=0.5),
        _view(contact_id="b", leg="B", shadow_height_m=0.2, seabed="rough"),
    ]
    row = {"decision": "cone", "visible_height_m": 0.5, "conflict": 0.4, "evidence_seabed": 0.25}
    reasons = decision_reasons(row, views)
    assert "2 views from 2 legs, the views' own decisions: 2 cone" in reasons
    assert any(
        r.startswith("1 view(s) saw a truncated shadow (height down to 40%") for r in reasons
    )
    assert "the views and the other evidence disagree (conflict 0.40 in their combination)" in (
        reasons
    )
    assert any(r.startswith("seabed 1 smooth, 1 rough") for r in reasons)
    assert "seabed evidence: 0.250" in reasons
    no_fit = decision_reasons(
        {"decision": "clutter"},
        [_view(cone_omega_final=0.0, sphere_omega_final=0.0, cylinder_omega_final=0.0)],
    )
    assert any(r.startswith("no mine shape fits the shadow") for r in no_fit)


# ----------------------------------------------------------------------------- real data


@pytest.mark.realdata
def test_scotsman_page_says_why_the_classifier_mine_calls_became_clutter(scotsman_xtf, tmp_path):
    """`mlo classify` calls some Scotsman views mines; `mlo run` makes every target
    clutter. Each target whose view was called a mine says it was the height evidence;
    each of the others says its view was flagged by extraction (or fitted no mine)."""
    out = tmp_path / "out"
    with pytest.warns(NavigationRepairWarning):
        run_survey([scotsman_xtf], out, scheduler="synchronous")
    targets = pd.read_csv(out / "targets.csv", keep_default_na=False, na_values=[""])
    contacts = pd.read_csv(out / "contacts.csv", keep_default_na=False, na_values=[""])
    page = _parse(out / "review.html")
    assert len(page.sections) == len(targets) > 0
    text = " ".join(page.text)
    mine_views = contacts[contacts["decision"].isin(["cylinder", "sphere", "cone"])]
    assert len(mine_views)  # the classifier's mine calls
    for _, row in targets.iterrows():
        views = contacts[contacts["target_id"] == row["target_id"]]
        reasons = row["reasons"].split(";")
        if row["decision"] == "clutter" and views["target_id"].isin(mine_views["target_id"]).any():
            assert any("min_height_m" in r and "into clutter" in r for r in reasons), reasons
        else:
            assert any(
                "false alarm" in r or "min_height_m" in r or "no mine shape" in r for r in reasons
            ), reasons
        for reason in reasons:  # the page says the same (html.parser unescapes the text)
            assert reason in text
