"""Tests of mlo.evidence: Table 1, Dempster's rule against pyds, rule properties."""

from __future__ import annotations

import numpy as np
import pyds
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from mlo import evidence as ev

TOL = 1e-12


def random_mass(rng: np.random.Generator, *, p_zero: float = 0.5) -> np.ndarray:
    """A random normalised mass with a random set of focal elements."""
    while True:
        w = rng.random(15) * (rng.random(15) > p_zero)
        if w.sum() > 0:
            break
    return np.concatenate([[0.0], w / w.sum()])


def to_pyds(m: np.ndarray) -> pyds.MassFunction:
    return pyds.MassFunction(
        {
            frozenset(ev.FRAME[i] for i in range(4) if a >> i & 1): float(m[a])
            for a in range(1, 16)
            if m[a] > 0
        }
    )


def from_pyds(mf: pyds.MassFunction) -> np.ndarray:
    out = np.zeros(16)
    for focal, value in mf.items():
        out[sum(ev.bit(name) for name in focal)] += value
    return out


# ------------------------------------------------------------------ Table 1


def test_table1_decisions():
    for expected, omegas, _paper in ev.table1_rows():
        m = ev.mass_from_memberships(*omegas)
        assert ev.decide(m) == expected


def test_table1_beliefs_printed(capsys):
    lines = ["row       ours Bel(cyl, sph, cone, clutter)   paper"]
    for name, omegas, paper in ev.table1_rows():
        bel = ev.singleton_beliefs(ev.mass_from_memberships(*omegas))
        lines.append(f"{name:9s} {np.array2string(bel, precision=3)}   {paper}")
        # Within the differences explained in the docstring of mass_from_memberships.
        np.testing.assert_allclose(bel, paper, atol=0.06)
    with capsys.disabled():
        print("\nTable 1 (mlo.evidence.mass_from_memberships, t = 0.18)\n" + "\n".join(lines))


def test_table1_exact_values_documented():
    # The values the docstring quotes.
    got = [
        np.round(ev.singleton_beliefs(ev.mass_from_memberships(*w)), 3)
        for _, w, _ in ev.table1_rows()
    ]
    np.testing.assert_allclose(got[0], [0.728, 0, 0, 0.186])
    np.testing.assert_allclose(got[1], [0, 0.781, 0, 0.141])
    np.testing.assert_allclose(got[2], [0, 0.292, 0.439, 0.079])
    np.testing.assert_allclose(got[3], [0.421, 0, 0, 0.474])


@pytest.mark.parametrize("kappa", [0.05, 0.2, 1 / 3, 0.6, 1.0])
@pytest.mark.parametrize("ignorance", [0.0, 0.05, 0.1, 0.3])
def test_table1_decisions_do_not_hinge_on_tuning(kappa, ignorance):
    for expected, omegas, _ in ev.table1_rows():
        m = ev.mass_from_memberships(*omegas, ignorance=ignorance, sphere_cone_ambiguity=kappa)
        assert ev.decide(m) == expected


def test_cone_tie_rule_is_general():
    # Equal sphere and cone support always goes to the cone, at any level.
    w = np.linspace(0.5, 1.0, 11)
    m = ev.mass_from_memberships(0.0, w, w)
    assert np.all(ev.decide(m) == "cone")
    # A sphere alone keeps its full support (no mass on the union).
    m = ev.mass_from_memberships(0.0, 0.9, 0.0)
    assert m[ev.SPHERE_CONE] == 0.0
    assert ev.decide(m) == "sphere"
    # A clearly better sphere still wins against a weaker cone.
    assert ev.decide(ev.mass_from_memberships(0.0, 1.0, 0.5)) == "sphere"


def test_clutter_boundary_is_sqrt_threshold():
    for t in (0.05, 0.18, 0.3, 0.6):
        edge = np.sqrt(t)
        assert ev.decide(ev.mass_from_memberships(edge + 1e-6, 0, 0, clutter_threshold=t)) == (
            "cylinder"
        )
        assert ev.decide(ev.mass_from_memberships(edge - 1e-6, 0, 0, clutter_threshold=t)) == (
            "clutter"
        )


def test_threshold_sweep_is_monotone():
    ts = np.linspace(0.01, 1.0, 50)
    bel_clutter = [
        ev.singleton_beliefs(ev.mass_from_memberships(0.7, 0.1, 0.0, clutter_threshold=t))[3]
        for t in ts
    ]
    steps = np.diff(bel_clutter)
    # Strictly increasing while t < omega_max (0.7), constant once fully clutter-like.
    assert np.all(steps[ts[1:] < 0.7] > 0)
    assert np.all(np.abs(steps[ts[:-1] >= 0.7]) < TOL)


def test_memberships_batched_match_scalar():
    rng = np.random.default_rng(3)
    w = rng.random((7, 3))
    batched = ev.mass_from_memberships(w[:, 0], w[:, 1], w[:, 2])
    assert batched.shape == (7, 16)
    for i in range(7):
        np.testing.assert_array_equal(batched[i], ev.mass_from_memberships(*w[i]))
    np.testing.assert_allclose(batched.sum(axis=-1), 1.0, atol=TOL)


def test_all_zero_memberships_are_clutter():
    m = ev.mass_from_memberships(0, 0, 0)
    assert ev.decide(m) == "clutter"
    np.testing.assert_allclose(m[8], 1 / 1.1)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"omega_cyl": 1.2}, "omega_cyl"),
        ({"omega_sph": -0.1}, "omega_sph"),
        ({"omega_cone": np.nan}, "omega_cone"),
        ({"clutter_threshold": 0.0}, "clutter_threshold"),
        ({"clutter_threshold": 1.5}, "clutter_threshold"),
        ({"ignorance": -1.0}, "ignorance"),
        ({"sphere_cone_ambiguity": 2.0}, "sphere_cone_ambiguity"),
    ],
)
def test_memberships_bad_input(kwargs, match):
    args = {"omega_cyl": 0.5, "omega_sph": 0.5, "omega_cone": 0.5}
    args.update(kwargs)
    w = (args.pop("omega_cyl"), args.pop("omega_sph"), args.pop("omega_cone"))
    with pytest.raises(ev.MassError, match=match):
        ev.mass_from_memberships(*w, **args)


# ------------------------------------------------- against an independent package


@pytest.mark.parametrize("seed", range(5))
def test_dempster_matches_pyds(seed):
    rng = np.random.default_rng(seed)
    for _ in range(40):
        m1, m2 = random_mass(rng), random_mass(rng)
        ref_conflict = to_pyds(m1).combine_conjunctive(to_pyds(m2), normalization=False)[
            frozenset()
        ]
        if ref_conflict >= 1.0 - 1e-9:
            continue
        ours, k = ev.combine(m1, m2)
        ref = from_pyds(to_pyds(m1).combine_conjunctive(to_pyds(m2)))
        np.testing.assert_allclose(ours, ref, atol=TOL, rtol=0)
        assert abs(k - ref_conflict) < TOL


@pytest.mark.parametrize("seed", range(3))
def test_combine_many_matches_pyds(seed):
    rng = np.random.default_rng(100 + seed)
    views = [random_mass(rng, p_zero=0.2) for _ in range(6)]
    ours, _ = ev.combine_many(views)
    ref = to_pyds(views[0])
    for m in views[1:]:
        ref = ref.combine_conjunctive(to_pyds(m))
    np.testing.assert_allclose(ours, from_pyds(ref), atol=TOL, rtol=0)


@pytest.mark.parametrize("seed", range(3))
def test_belief_plausibility_pignistic_match_pyds(seed):
    rng = np.random.default_rng(200 + seed)
    for _ in range(20):
        m = random_mass(rng)
        mf = to_pyds(m)
        bel, pl, bet = ev.belief(m), ev.plausibility(m), ev.pignistic(m)
        for a in range(1, 16):
            subset = frozenset(ev.FRAME[i] for i in range(4) if a >> i & 1)
            assert abs(bel[a] - mf.bel(subset)) < TOL
            assert abs(pl[a] - mf.pl(subset)) < TOL
        ref_bet = mf.pignistic()
        for i, name in enumerate(ev.FRAME):
            assert abs(bet[i] - ref_bet[frozenset([name])]) < TOL


# ------------------------------------------------------------- hand-made cases


def test_yager_and_dubois_prade_by_hand():
    m1 = ev.mass_from_dict({"cylinder": 0.6, "sphere": 0.3, "Theta": 0.1})
    m2 = ev.mass_from_dict({"sphere": 0.5, "clutter": 0.4, "Theta": 0.1})
    # Products: cyl*sph .30 (conflict), cyl*clu .24 (conflict), cyl*T .06 -> cyl,
    # sph*sph .15 -> sph, sph*clu .12 (conflict), sph*T .03 -> sph,
    # T*sph .05 -> sph, T*clu .04 -> clu, T*T .01 -> T.  K = 0.66.
    y, k = ev.combine(m1, m2, rule="yager")
    assert k == pytest.approx(0.66, abs=TOL)
    expected = ev.mass_from_dict({"cylinder": 0.06, "sphere": 0.23, "clutter": 0.04, "Theta": 0.67})
    np.testing.assert_allclose(y, expected, atol=TOL)
    dp, k = ev.combine(m1, m2, rule="dubois_prade")
    expected = ev.mass_from_dict(
        {
            "cylinder": 0.06,
            "sphere": 0.23,
            "clutter": 0.04,
            "Theta": 0.01,
            ("cylinder", "sphere"): 0.30,
            ("cylinder", "clutter"): 0.24,
            ("sphere", "clutter"): 0.12,
        }
    )
    np.testing.assert_allclose(dp, expected, atol=TOL)
    d, k = ev.combine(m1, m2)
    expected = np.zeros(16)
    expected[[1, 2, 8, 15]] = np.array([0.06, 0.23, 0.04, 0.01]) / 0.34
    np.testing.assert_allclose(d, expected, atol=TOL)
    assert k == pytest.approx(0.66, abs=TOL)


def test_dubois_prade_many_uses_union_of_all_conflicting_sets():
    views = [ev.mass_from_dict({name: 1.0}) for name in ("cylinder", "sphere", "cone")]
    out, k = ev.combine_many(views, rule="dubois_prade")
    assert k == 1.0
    np.testing.assert_allclose(out, ev.mass_from_dict({("cylinder", "sphere", "cone"): 1.0}))


def test_dempster_total_conflict_falls_back_to_dubois_prade():
    m1 = ev.mass_from_dict({"cylinder": 0.7, "sphere": 0.3})
    m2 = ev.mass_from_dict({"cone": 1.0})
    out, k = ev.combine(m1, m2)
    assert k == 1.0
    np.testing.assert_allclose(
        out, ev.mass_from_dict({("cylinder", "cone"): 0.7, ("sphere", "cone"): 0.3})
    )


def test_discount():
    m = ev.mass_from_memberships(0.9, 0.0, 0.0)
    np.testing.assert_array_equal(ev.discount(m, 1.0), m)
    np.testing.assert_array_equal(ev.discount(m, 0.0), ev.vacuous())
    half = ev.discount(m, 0.5)
    np.testing.assert_allclose(half[1], m[1] / 2)
    np.testing.assert_allclose(half[15], m[15] / 2 + 0.5)
    batch = ev.discount(np.stack([m, m]), [0.2, 0.8])
    np.testing.assert_allclose(batch[1], ev.discount(m, 0.8))
    with pytest.raises(ev.MassError, match="reliability"):
        ev.discount(m, 1.5)


def test_decide_ties_and_batches():
    assert ev.decide(ev.vacuous()) == "cylinder"  # all tied: FRAME order
    m = ev.mass_from_dict({("sphere", "cone"): 0.5, "cone": 0.25, "sphere": 0.25})
    assert ev.decide(m) == "sphere"  # tied belief and pignistic: FRAME order
    m = ev.mass_from_dict({("sphere", "cone"): 0.5, "cone": 0.25, ("cone", "clutter"): 0.25})
    assert ev.decide(m) == "cone"
    batch = np.stack([ev.mass_from_memberships(*w) for _, w, _ in ev.table1_rows()])
    assert list(ev.decide(batch)) == ["cylinder", "sphere", "cone", "clutter"]


def test_batched_combine_matches_loop():
    rng = np.random.default_rng(9)
    a = np.stack([random_mass(rng, p_zero=0.3) for _ in range(5)])
    b = np.stack([random_mass(rng, p_zero=0.3) for _ in range(5)])
    for rule in ev.RULES:
        out, k = ev.combine(a, b, rule=rule)
        assert out.shape == (5, 16)
        assert k.shape == (5,)
        for i in range(5):
            oi, ki = ev.combine(a[i], b[i], rule=rule)
            np.testing.assert_allclose(out[i], oi, atol=TOL)
            assert abs(k[i] - ki) < TOL


@pytest.mark.parametrize(
    ("mass", "match"),
    [
        (np.zeros(15), "last axis"),
        (np.r_[0.0, np.full(15, np.nan)], "NaN"),
        (np.r_[0.0, -0.1, 1.1, np.zeros(13)], "negative"),
        (np.r_[0.5, 0.5, np.zeros(14)], "empty set"),
        (np.r_[0.0, 0.5, np.zeros(14)], "sum to 1"),
    ],
)
def test_bad_masses(mass, match):
    with pytest.raises(ev.MassError, match=match):
        ev.belief(mass)


def test_bad_rule_lists_valid_rules():
    m = ev.vacuous()
    with pytest.raises(ev.MassError, match="dubois_prade"):
        ev.combine(m, m, rule="murphy")


def test_names():
    assert ev.subset_name(6) == "{sphere,cone}"
    assert ev.subset_name(15) == "Theta"
    assert ev.subset_name(8) == "clutter"
    with pytest.raises(ev.MassError, match="unknown class"):
        ev.bit("mine")


# ------------------------------------------------------------ property tests

weights = st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=15, max_size=15).filter(
    lambda w: sum(w) > 1e-3
)


def as_mass(w) -> np.ndarray:
    w = np.asarray(w)
    return np.concatenate([[0.0], w / w.sum()])


@settings(max_examples=150, deadline=None)
@given(weights, weights, st.sampled_from(ev.RULES))
def test_valid_and_commutative(w1, w2, rule):
    m1, m2 = as_mass(w1), as_mass(w2)
    a, ka = ev.combine(m1, m2, rule=rule)
    b, kb = ev.combine(m2, m1, rule=rule)
    assert np.all(a >= 0)
    assert a[0] == 0
    assert abs(a.sum() - 1) < TOL
    assert np.all(np.isfinite(a))
    np.testing.assert_allclose(a, b, atol=TOL, rtol=0)
    assert abs(ka - kb) < TOL
    assert 0.0 <= ka <= 1.0


@settings(max_examples=150, deadline=None)
@given(weights, weights, weights)
def test_dempster_associative(w1, w2, w3):
    m1, m2, m3 = as_mass(w1), as_mass(w2), as_mass(w3)
    m12, k12 = ev.combine(m1, m2)
    m23, k23 = ev.combine(m2, m3)
    assume(k12 < 1.0 and k23 < 1.0)
    left, kl = ev.combine(m12, m3)
    right, kr = ev.combine(m1, m23)
    assume(kl < 1.0 and kr < 1.0)
    np.testing.assert_allclose(left, right, atol=TOL, rtol=0)
    many, _ = ev.combine_many([m1, m2, m3])
    np.testing.assert_allclose(left, many, atol=TOL, rtol=0)


@settings(max_examples=100, deadline=None)
@given(weights, st.sampled_from(ev.RULES))
def test_vacuous_is_identity(w, rule):
    m = as_mass(w)
    out, k = ev.combine(m, ev.vacuous(), rule=rule)
    np.testing.assert_allclose(out, m, atol=TOL, rtol=0)
    assert k == 0.0


@settings(max_examples=100, deadline=None)
@given(st.floats(0, 1), st.floats(0, 1), st.floats(0, 1), st.floats(0.01, 1), st.floats(0, 1))
def test_memberships_give_valid_masses(wc, ws, wn, t, kappa):
    m = ev.mass_from_memberships(wc, ws, wn, clutter_threshold=t, sphere_cone_ambiguity=kappa)
    assert np.all(m >= 0)
    assert abs(m.sum() - 1) < TOL
    bel, pl = ev.belief(m), ev.plausibility(m)
    assert np.all(bel <= pl + TOL)
    assert abs(ev.pignistic(m).sum() - 1) < TOL


def test_ramp_rises_falls_and_clips():
    np.testing.assert_array_equal(ev.ramp([-1.0, 0.0, 0.25, 0.5, 2.0], 0.0, 0.5), [0, 0, 0.5, 1, 1])
    np.testing.assert_array_equal(ev.ramp([20.0, 45.0, 70.0], 60.0, 30.0), [1.0, 0.5, 0.0])
    assert ev.ramp(0.1, 0.0, 0.2).ndim == 0


def test_module_examples_run():
    import doctest

    result = doctest.testmod(ev)
    assert result.attempted >= 8 and result.failed == 0
