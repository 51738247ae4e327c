"""mlo.evidence: Table 1 against the paper, speed against pyds, robustness against a naive rule.

``python -m benchmarks evidence [--quick]`` prints

1. the paper's Table 1 memberships with our beliefs beside the paper's;
2. the clutter threshold's effect: the single-class membership above which a
   view is called a mine (sqrt(t)), and Bel(clutter) of the Table 1 rows;
3. time per combination: ours (one pair, a batch of pairs, one target's 5
   views, 1000 views) side by side with the code path before issue #21 (kept
   here as :func:`before_combine`) and the independent ``pyds`` package on the
   same masses, the largest differences, the time of one mass's belief,
   plausibility, decision and discount, and the first-call cost of the compiled
   pair kernel in a fresh process;
4. the stress cases where a textbook float64 Dempster rule (products, then
   divide by ``1 - K``) fails, and what ours returns.
"""

from __future__ import annotations

import subprocess
import sys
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


def _before_validate(m, *, name: str = "mass", atol: float = 1e-9) -> np.ndarray:
    """validate_mass as it was before issue #21 (numpy reductions only; no error details)."""
    arr = np.asarray(m, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 16:
        raise ev.MassError(f"{name} must have last axis of length 16")
    total = arr.sum(axis=-1)
    if arr.min() >= 0 and not arr[..., 0].any() and np.abs(total - 1.0).max() <= atol:
        return arr
    raise ev.MassError(f"{name} is not a valid mass")


def before_combine(m1, m2, *, rule: str = "dempster"):
    """combine as it was before issue #21: two validations, a stack, combine_many's
    generic path with its own validation (the kernels of ``_combine_rows`` unchanged)."""
    if rule not in ev.RULES:
        raise ev.MassError(f"unknown rule {rule!r}")
    a = _before_validate(m1, name="m1")
    b = _before_validate(m2, name="m2")
    shape = np.broadcast_shapes(a.shape, b.shape)
    arr = _before_validate(
        np.stack([np.broadcast_to(a, shape), np.broadcast_to(b, shape)]), name="masses"
    )
    batch = arr.shape[1:-1]
    views = arr.reshape(arr.shape[0], -1, 16)
    out, conflict = ev._combine_rows(views, rule)
    out = out.reshape(*batch, 16)
    conflict = conflict.reshape(batch)
    return (out, float(conflict)) if conflict.ndim == 0 else (out, conflict)


def _per_call_us(fn, calls: int, repeat: int) -> float:
    """Best over ``repeat`` runs of the mean time of ``calls`` calls, in us."""
    return 1e6 * _best_time(lambda: [fn() for _ in range(calls)], repeat) / calls


def _first_call_s() -> tuple[float, float]:
    """Seconds to import mlo.evidence, then for the first pair (numba import and
    compiled-code load), in a fresh process."""
    code = (
        "import time; t0 = time.perf_counter(); from mlo import evidence as ev; "
        "t1 = time.perf_counter(); ev.combine(ev.vacuous(), ev.vacuous()); "
        "print(t1 - t0, time.perf_counter() - t1)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    t_import, t_first = map(float, done.stdout.split())
    return t_import, t_first


def speed(quick: bool) -> None:
    rng = np.random.default_rng(0)
    n_batch = 10_000 if quick else 100_000
    n_views = 200 if quick else 1000
    calls, repeat = (200, 10) if quick else (2000, 30)
    a, b = _random_masses(rng, n_batch), _random_masses(rng, n_batch)
    views = _random_masses(rng, n_views)
    a0, b0 = a[0], b[0]
    pa, pb = _to_pyds(a0), _to_pyds(b0)
    t_import, t_first = _first_call_s()
    ev.combine(a0, b0)  # compiled (or loaded) before timing
    # Interleaved, so that the machine's load weighs on both alike.
    t_ours, t_before = np.inf, np.inf
    for _ in range(repeat):
        t_ours = min(t_ours, _per_call_us(lambda: ev.combine(a0, b0), calls, 1))
        t_before = min(t_before, _per_call_us(lambda: before_combine(a0, b0), calls // 10, 1))
    t_pyds = _per_call_us(lambda: pa.combine_conjunctive(pb), calls // 10, repeat)
    t_batch = _best_time(lambda: ev.combine(a, b), 3)
    t_batch_before = _best_time(lambda: before_combine(a, b), 3)
    t_many = _best_time(lambda: ev.combine_many(views), 3)
    few = views[:5]
    t_five = _per_call_us(lambda: ev.combine_many(few), calls, repeat)
    t_five_before = _per_call_us(
        lambda: ev._combine_rows(_before_validate(few)[:, None], "dempster"), calls // 10, repeat
    )
    singles = {
        "belief": lambda: ev.belief(a0),
        "plausibility": lambda: ev.plausibility(a0),
        "decide": lambda: ev.decide(a0),
        "discount": lambda: ev.discount(a0, 0.7),
        "validate_mass": lambda: ev.validate_mass(a0),
    }
    t_singles = {k: _per_call_us(f, calls, repeat) for k, f in singles.items()}
    pviews = [_to_pyds(m) for m in views]

    def pyds_many():
        acc = pviews[0]
        for mf in pviews[1:]:
            acc = acc.combine_conjunctive(mf)
        return acc

    t_pyds_many = _best_time(pyds_many, 1)
    diff_pair = np.max(np.abs(ev.combine(a0, b0)[0] - _from_pyds(pa.combine_conjunctive(pb))))
    diff_before = max(
        np.max(np.abs(ev.combine(a[i], b[i], rule=r)[0] - before_combine(a[i], b[i], rule=r)[0]))
        for i in range(200)
        for r in ev.RULES
    )
    diff_many = np.max(np.abs(ev.combine_many(views)[0] - _from_pyds(pyds_many())))
    print("\nspeed (best of several runs, one process, side by side)")
    print(f"one pair: {t_ours:.2f} us (before: {t_before:.1f} us; pyds {t_pyds:.1f} us)")
    per_pair = 1e6 * t_batch / n_batch
    per_pair_before = 1e6 * t_batch_before / n_batch
    print(
        f"{n_batch} pairs batched: {1e3 * t_batch:.1f} ms, {per_pair:.2f} us/pair "
        f"(before: {per_pair_before:.2f} us/pair)"
    )
    print(f"5 views (one target): {t_five:.2f} us (before: {t_five_before:.1f} us)")
    print(f"{n_views} views:  ours {1e3 * t_many:8.1f} ms   pyds {1e3 * t_pyds_many:8.1f} ms")
    print("one mass: " + ", ".join(f"{k} {v:.2f} us" for k, v in t_singles.items()))
    print(
        f"fresh process: import mlo.evidence {t_import:.2f} s, first pair {t_first:.2f} s "
        "(numba import and load of the cached kernel; compiled once per machine)"
    )
    print(
        f"max |ours - pyds|: one pair {diff_pair:.1e}, {n_views} views {diff_many:.1e}; "
        f"max |ours - before| over 200 pairs x 3 rules {diff_before:.1e}"
    )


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
