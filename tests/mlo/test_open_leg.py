"""mlo.io.open_leg and its table of readers; the one per-leg chain mlo.extract.find_contacts."""

from __future__ import annotations

import doctest
import warnings

import numpy as np
import pytest

import mlo.extract.contacts
import mlo.io.registry
from mlo.errors import MLOError
from mlo.io import (
    READERS,
    NavigationRepairWarning,
    Reader,
    UnknownFormatError,
    open_leg,
    open_xtf,
    reader_for,
    suffixes,
    write_xtf,
)
from tests.mlo.test_io_write import synthetic_leg


@pytest.fixture
def xtf_leg(tmp_path):
    leg = synthetic_leg(np.random.default_rng(3), n_pings=20, n_samples=50)
    return write_xtf(leg, tmp_path / "L7.xtf")


def test_the_table_holds_xtf_and_is_read_only():
    assert list(READERS) == ["xtf"]
    assert READERS["xtf"].open is open_xtf
    assert suffixes() == (".xtf",)
    with pytest.raises(TypeError):
        READERS["jsf"] = READERS["xtf"]  # type: ignore[index]


@pytest.mark.parametrize("bad", [(), ("xtf",), (".XTF",)])
def test_a_reader_refuses_suffixes_that_would_never_match(bad):
    with pytest.raises(ValueError, match="suffixes must be lower case"):
        Reader(name="x", suffixes=bad, open=open_xtf, description="")


@pytest.mark.parametrize("name", ["L7.xtf", "L7.XTF", "L7.Xtf"])
def test_open_leg_dispatches_on_the_suffix_case_insensitively(xtf_leg, name):
    path = xtf_leg.rename(xtf_leg.with_name(name))
    assert reader_for(path).name == "xtf"
    leg = open_leg(path, block_pings=7, leg_id="mine")
    same = open_xtf(path, block_pings=7, leg_id="mine")
    assert leg.attrs == same.attrs
    assert leg["intensity"].chunks == same["intensity"].chunks
    np.testing.assert_array_equal(leg["intensity"].values, same["intensity"].values)


@pytest.mark.parametrize(
    ("name", "what"), [("leg.jsf", "suffix '.jsf'"), ("leg", "no suffix"), ("leg.xtf.gz", ".gz")]
)
def test_an_unknown_format_is_refused_naming_the_file_and_the_formats(tmp_path, name, what):
    path = tmp_path / name
    path.write_bytes(b"\x7b" * 2000)  # never read: the suffix decides
    with pytest.raises(UnknownFormatError, match="unknown sonar file format") as info:
        open_leg(path)
    assert isinstance(info.value, MLOError) and info.value.path == path
    assert str(path) in str(info.value) and what in str(info.value)
    assert info.value.problem.endswith("known formats: xtf (.xtf)")


def test_errors_of_the_reader_pass_through(tmp_path):
    with pytest.raises(MLOError, match="no such file"):
        open_leg(tmp_path / "missing.xtf")


def test_repair_warnings_point_at_the_caller_through_either_entry(tmp_path):
    leg = synthetic_leg(np.random.default_rng(4), n_pings=20, n_samples=50)
    leg = leg.assign_coords(lat=("ping", np.r_[0.0, leg["lat"].values[1:]]))
    leg = leg.assign_coords(lon=("ping", np.r_[0.0, leg["lon"].values[1:]]))
    path = write_xtf(leg, tmp_path / "nav.xtf")
    for fn in (open_leg, open_xtf):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", NavigationRepairWarning)
            opened = fn(path)
        assert [w.category for w in caught] == [NavigationRepairWarning]
        assert caught[0].filename == __file__, fn.__name__
        assert "1 dropped at the ends" in str(caught[0].message)
        assert opened.attrs["open_warnings"] == str(caught[0].message)


def _run_doctests(obj, name):
    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    tests = finder.find(obj, name, globs={})
    assert tests and any(t.examples for t in tests)
    for test in tests:
        runner.run(test)
    return runner.summarize(verbose=False)


@pytest.mark.slow
def test_the_examples_of_open_leg_and_find_contacts_run():
    assert _run_doctests(mlo.io.registry.open_leg, "open_leg").failed == 0
    assert _run_doctests(mlo.extract.contacts.find_contacts, "find_contacts").failed == 0
