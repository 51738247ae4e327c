"""mlo.evidence: Table 1 against the paper, speed against pyds, robustness against a naive rule.

``python -m benchmarks evidence [--quick]`` prints

1. the paper's Table 1 memberships with our beliefs beside the paper's;
2. the clutter threshold's effect: the single-class membership above which a
   view is called a mine (sqrt(t)), and Bel(clutter) of the Table 1 rows;
3. time per combination: ours (one pair, a batch of pairs, 1000 views) side by
   side with the independent ``pyds`` package on the same masses, and the
   largest difference between the two;
4. the stress cases where a textbook float64 Dempster rule (products, then
   divide by ``1 - K``) fails, and what ours returns.
"""

from __future__ import annotations

import time

import numpy as np
import pyds

from mlo import evidence as ev


def _to_pyds(m: np.ndarray) -> pyds.MassFunction:
    return pyds.MassFunction(
        {
            frozenset(ev.FRAME[i] for i in range(4) if a >> i & 1): float(m[a])
            for a in range(1, 16)
            if m[a] > 0
        }
    )


def _from_pyds(mf: pyds.MassFunction) -> np.ndarray:
    out = np.zeros(16)
    for focal, value in mf.items():
        out[sum(ev.bit(name) for name in focal)] += value
    return out


def naive_dempster(m1: np.ndarray, m2: np.ndarray) -> np.ndarray:
    """Textbook float64 Dempster's rule: scatter the products, divide by 1 - K."""
    prod = np.outer(m1, m2).ravel()
    out = np.bincount(np.bitwise_and.outer(np.arange(16), np.arange(16)).ravel(), prod, 16)
    k = out[0]
    out[0] = 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        return out / (1.0 - k)


def _random_masses(rng: np.random.Generator, n: int) -> np.ndarray:
    w = rng.random((n, 3)) ** 2
    return ev.mass_from_memberships(w[:, 0], w[:, 1], w[:, 2])


def _best_time(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def table1() -> None:
    print("Table 1 (clutter threshold 0.18): ours | paper")
    print(f"{'row':9s} {'omega cyl/sph/cone':>19s}   {'Bel cyl   sph  cone clutter':>28s}   paper")
    for name, omegas, paper in ev.table1_rows():
        m = ev.mass_from_memberships(*omegas)
        bel = ev.singleton_beliefs(m)
        decision = ev.decide(m)
        cells = " ".join(f"{b:5.3f}" for b in bel)
        ref = " ".join(f"{b:5.3f}" for b in paper)
        print(
            f"{name:9s} {'/'.join(f'{w:g}' for w in omegas):>19s}   {cells}   {ref}  -> {decision}"
        )


def threshold_sweep() -> None:
    print("\nclutter threshold t: mine/clutter boundary on a single-class membership, and")
    print("Bel(clutter) of the Table 1 rows (decisions in brackets)")
    for t in (0.05, 0.1, 0.18, 0.3, 0.5):
        row = []
        for _, omegas, _ in ev.table1_rows():
            m = ev.mass_from_memberships(*omegas, clutter_threshold=t)
            row.append(f"{ev.singleton_beliefs(m)[3]:.3f} ({ev.decide(m)[:3]})")
        print(f"t={t:4.2f}  boundary {np.sqrt(t):.3f}   " + "  ".join(row))


def speed(quick: bool) -> None:
    rng = np.random.default_rng(0)
    n_batch = 10_000 if quick else 100_000
    n_views = 200 if quick else 1000
    a, b = _random_masses(rng, n_batch), _random_masses(rng, n_batch)
    views = _random_masses(rng, n_views)
    pa, pb = _to_pyds(a[0]), _to_pyds(b[0])
    t_ours = _best_time(lambda: ev.combine(a[0], b[0]), 200)
    t_pyds = _best_time(lambda: pa.combine_conjunctive(pb), 200)
    t_batch = _best_time(lambda: ev.combine(a, b), 3)
    t_many = _best_time(lambda: ev.combine_many(views), 3)
    pviews = [_to_pyds(m) for m in views]

    def pyds_many():
        acc = pviews[0]
        for mf in pviews[1:]:
            acc = acc.combine_conjunctive(mf)
        return acc

    t_pyds_many = _best_time(pyds_many, 1)
    diff_pair = np.max(np.abs(ev.combine(a[0], b[0])[0] - _from_pyds(pa.combine_conjunctive(pb))))
    diff_many = np.max(np.abs(ev.combine_many(views)[0] - _from_pyds(pyds_many())))
    print("\nspeed (best of several runs, one process, side by side)")
    print(f"one pair:              ours {1e6 * t_ours:8.1f} us   pyds {1e6 * t_pyds:8.1f} us")
    per_pair = 1e6 * t_batch / n_batch
    print(f"{n_batch} pairs batched: ours {1e3 * t_batch:8.1f} ms   ({per_pair:.2f} us/pair)")
    print(f"{n_views} views:  ours {1e3 * t_many:8.1f} ms   pyds {1e3 * t_pyds_many:8.1f} ms")
    print(f"max |ours - pyds|: one pair {diff_pair:.1e}, {n_views} views {diff_many:.1e}")


def stress() -> None:
    print("\nstress cases: textbook float64 Dempster vs mlo.evidence")
    cases = []
    eps = 1e-15
    m1 = ev.mass_from_dict({"cylinder": 1 - eps, "Theta": eps})
    m2 = ev.mass_from_dict({"sphere": 0.25, "cone": 0.75})
    cases.append(("K = 1 - 1e-15", m1, m2, m2))
    tiny = 1e-300
    m1 = ev.mass_from_dict({"cylinder": 1.0, "sphere": tiny})
    m2 = ev.mass_from_dict({"cone": 1.0, "sphere": tiny})
    cases.append(("masses 1e-300", m1, m2, ev.mass_from_dict({"sphere": 1.0})))
    m1 = ev.mass_from_dict({"cylinder": 1.0})
    m2 = ev.mass_from_dict({"sphere": 1.0})
    cases.append(("K exactly 1", m1, m2, ev.mass_from_dict({("cylinder", "sphere"): 1.0})))
    for name, m1, m2, expected in cases:
        naive = naive_dempster(m1, m2)
        ours, k = ev.combine(m1, m2)
        err_naive = np.max(np.abs(naive - expected)) if np.all(np.isfinite(naive)) else np.nan
        print(
            f"{name:16s} naive: finite={np.all(np.isfinite(naive))!s:5s} err={err_naive:.1e}   "
            f"ours: err={np.max(np.abs(ours - expected)):.1e} K={k:.17g}"
        )
    a = ev.mass_from_dict({"cylinder": 0.9, "sphere": 0.1})
    b = ev.mass_from_dict({"cylinder": 0.1, "sphere": 0.9})
    views = np.stack([a, b] * 500)
    acc = views[0]
    for m in views[1:]:
        acc = naive_dempster(acc, m)
    # The same without renormalising each step: one normalisation at the end.
    inter = np.bitwise_and.outer(np.arange(16), np.arange(16)).ravel()
    raw = views[0]
    for m in views[1:]:
        raw = np.bincount(inter, np.outer(raw, m).ravel(), 16)
    with np.errstate(divide="ignore", invalid="ignore"):
        one_shot = raw[1:] / raw[1:].sum()
    ours, _ = ev.combine_many(views)
    rng = np.random.default_rng(1)
    shuffled = [ev.combine_many(views[rng.permutation(1000)])[0] for _ in range(3)]
    spread = max(np.max(np.abs(s - ours)) for s in shuffled)
    print(
        f"1000 views, normaliser 1e-523: naive renormalised per step ends with sum "
        f"{acc.sum():.3g}, min {acc.min():.3g} (dividing by 1 - K amplifies the rounding "
        f"of the sum about 11x per step); naive normalised once finite="
        f"{np.all(np.isfinite(one_shot))!s}; ours cyl/sph = {ours[1]:.3f}/{ours[2]:.3f} "
        f"(exact 0.5/0.5), random orders differ by {spread:.1e}"
    )


def main(quick: bool = False) -> None:
    table1()
    threshold_sweep()
    speed(quick)
    stress()
