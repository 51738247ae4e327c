"""Dempster-Shafer evidence over the frame {cylinder, sphere, cone, clutter}.

Representation
--------------
A mass function is a float64 vector of length 16 indexed by *bitmask*: bit ``i``
set means ``FRAME[i]`` is in the subset (cylinder=1, sphere=2, cone=4, clutter=8,
{sphere, cone}=6, Theta=15). ``m[0]`` (the empty set) is 0 for normalised
masses. Every function accepts batches ``(..., 16)`` and broadcasts over the
leading axes.

Combination
-----------
Dempster's rule on bitmasks is the outer product of two mass vectors (256
products) scattered onto the index table ``A & B`` (a precomputed 16 x 16
``np.bitwise_and`` grid); no dicts of frozensets. The scatter-add is one
``np.bincount`` over the batch (or, for a few rows, a product with the 256 x 16
one-hot incidence matrix of that table). One pair of (16,) masses, the usual
case, goes through a kernel compiled with numba that checks both masses and
combines them in one pass (~1.3 us, against ~6 us for the fewest numpy calls);
a target's few views are chained through it. The private ``_*_unchecked``
kernels skip the checks, for loops over masses already validated (the fusion
loop of :mod:`pipeline.fuse`); the public functions always validate.

:func:`combine_many` combines the views one after the other in float64,
renormalising the non-conflicting mass after each view (Dempster's rule is
associative, so this is the n-ary rule, and each step's ``1 - K_i`` is summed
directly from the non-conflicting products, never computed as ``1 - K``). That
is exact to rounding unless some step keeps less than 1e-200 of non-conflicting
mass, where products flushed below float64's range (1e-308) could matter. Such
rows are recomputed in an *extended-exponent* arithmetic: every mass is split
by ``np.frexp`` into a mantissa in [0.5, 1) and an integer exponent, products
multiply mantissas and add exponents, and each target subset is summed after
aligning its terms to that subset's largest exponent (``np.ldexp``, with a
sort-by-target permutation and ``np.add.reduceat``). Nothing underflows however
small the masses (1e-300 times 1e-300 is kept as 1e-600) and conflict within
1e-300 of 1 is still resolved exactly; this is the "log-domain scaling" of the
mantissa/exponent kind, which, unlike ``log``/``exp``, keeps full float64
relative precision. Either way the result does not depend on the order of the
views beyond rounding (~1e-15).

Total conflict
--------------
When every product lands on the empty set (exact total conflict, ``K == 1``;
detected exactly, since no product underflows), Dempster's rule is undefined.
Here it then falls back to the Dubois-Prade rule over the same masses: the mass
of each conflicting combination goes to the *union* of its focal sets ("the
views disagree: it is one of these"), so the result is a valid normalised mass,
never NaN. The returned conflict is then exactly ``1.0``, which is how a caller
recognises the fallback. Conflict within rounding of 1 but not exactly 1 (for
instance ``1 - 1e-300``) is still Dempster's rule, computed exactly; the reported
``K`` may then round to ``1.0`` in float64.

Mass assignment
---------------
See :func:`mass_from_memberships` for the derivation and for the comparison
with the paper's Table 1.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mlo.errors import MLOError

__all__ = [
    "FRAME",
    "N_SUBSETS",
    "RULES",
    "SPHERE_CONE",
    "THETA",
    "MassError",
    "belief",
    "bit",
    "combine",
    "combine_many",
    "decide",
    "discount",
    "mass_from_dict",
    "mass_from_memberships",
    "pignistic",
    "plausibility",
    "ramp",
    "singleton_beliefs",
    "singleton_plausibilities",
    "subset_name",
    "table1_rows",
    "vacuous",
    "validate_mass",
    "validate_mass_parameters",
]

#: The frame of discernment; bit ``i`` of a subset index stands for ``FRAME[i]``.
FRAME: tuple[str, str, str, str] = ("cylinder", "sphere", "cone", "clutter")
#: Number of subsets of the frame.
N_SUBSETS = 16
#: Index of the whole frame (total ignorance).
THETA = 15
#: Index of the union {sphere, cone}.
SPHERE_CONE = 6
#: Combination rules accepted by :func:`combine` and :func:`combine_many`.
RULES: tuple[str, str, str] = ("dempster", "yager", "dubois_prade")

_BIT = {name: 1 << i for i, name in enumerate(FRAME)}
_IDX = np.arange(N_SUBSETS)
#: _INTER[a, b] = a & b, _UNION[a, b] = a | b (the combination index tables).
_INTER = np.bitwise_and.outer(_IDX, _IDX)
_UNION = np.bitwise_or.outer(_IDX, _IDX)
#: _SUBSET_OF[b, a]: b is a non-empty subset of a (Moebius sums for belief).
_SUBSET_OF = (np.bitwise_and.outer(_IDX, _IDX) == _IDX[:, None]) & (_IDX[:, None] != 0)
#: _MEETS[b, a]: b intersects a (plausibility).
_MEETS = _INTER != 0
_POPCOUNT = np.array([bin(i).count("1") for i in range(N_SUBSETS)])
#: _PIGNISTIC[a, x] = [x in a] / |a| (pignistic transform matrix, row 0 zero).
_PIGNISTIC = np.zeros((N_SUBSETS, len(FRAME)))
for _a in range(1, N_SUBSETS):
    for _x in range(len(FRAME)):
        if _a >> _x & 1:
            _PIGNISTIC[_a, _x] = 1.0 / _POPCOUNT[_a]
_SINGLETONS = np.array([1 << i for i in range(len(FRAME))])
#: The same tables in float64, so that ``np.dot`` of one mass is a single BLAS call
#: (a bool right-hand side is converted on every call).
_BELIEF_TABLE = _SUBSET_OF.astype(np.float64)
_PLAUSIBILITY_TABLE = _MEETS.astype(np.float64)
_SINGLETON_BELIEF = np.ascontiguousarray(_BELIEF_TABLE[:, _SINGLETONS])
_SINGLETON_PLAUSIBILITY = np.ascontiguousarray(_PLAUSIBILITY_TABLE[:, _SINGLETONS])
#: Singleton beliefs (columns 0-3) and pignistic probabilities (4-7): :func:`decide`.
_DECIDE_TABLE = np.hstack([_SINGLETON_BELIEF, _PIGNISTIC])
_ONE_MASS = (N_SUBSETS,)

#: Exponent used for an exact zero in the extended-exponent arithmetic.
_NEG = -(2**40)
#: Alignment shifts below this are zero in float64 anyway; clipping keeps ldexp's
#: exponent argument small.
_MIN_SHIFT = -1100


class MassError(MLOError, ValueError):
    """A mass function, membership or combination parameter is invalid."""


# --------------------------------------------------------------------------- subsets


def ramp(value: Any, lo: float, hi: float) -> np.ndarray:
    """0 at ``lo``, 1 at ``hi``, linear between, clipped (``lo > hi`` gives a falling ramp).

    The one ramp of the membership and evidence functions (:mod:`mlo.classify`,
    :mod:`pipeline.fuse`).

    Parameters
    ----------
    value : float or array_like
    lo, hi : float
        Where the ramp is 0 and where it is 1 (``lo != hi``).

    Returns
    -------
    ndarray
        float64, the shape of ``value`` (0-d for a scalar).

    Examples
    --------
    >>> ramp([0.0, 0.25, 1.0], 0.0, 0.5).tolist()
    [0.0, 0.5, 1.0]
    """
    return np.clip((np.asarray(value, dtype=np.float64) - lo) / (hi - lo), 0.0, 1.0)


def bit(name: str) -> int:
    """Bitmask of one frame element (``"cylinder"`` -> 1, ..., ``"clutter"`` -> 8)."""
    if name not in _BIT:
        msg = f"unknown class {name!r}; valid: {list(FRAME)}"
        raise MassError(msg)
    return _BIT[name]


def subset_name(index: int) -> str:
    """Readable name of a subset index, e.g. ``6`` -> ``"{sphere,cone}"``, ``15`` -> ``"Theta"``."""
    if not 0 <= int(index) < N_SUBSETS:
        msg = f"subset index must be in [0, {N_SUBSETS}), got {index}"
        raise MassError(msg)
    if index == THETA:
        return "Theta"
    if index == 0:
        return "{}"
    names = [FRAME[i] for i in range(len(FRAME)) if index >> i & 1]
    return names[0] if len(names) == 1 else "{" + ",".join(names) + "}"


def mass_from_dict(masses: Mapping[Any, float]) -> np.ndarray:
    """Build a mass vector from ``{subset: mass}``.

    A subset is a class name, an iterable of class names, ``"Theta"`` or a
    bitmask int. The result is validated (non-negative, sums to 1).

    Examples
    --------
    >>> m = mass_from_dict({"cylinder": 0.7, ("sphere", "cone"): 0.2, "Theta": 0.1})
    >>> float(m[1]), float(m[6]), float(m[15])
    (0.7, 0.2, 0.1)
    """
    m = np.zeros(N_SUBSETS)
    for key, value in masses.items():
        if isinstance(key, (int, np.integer)):
            idx = int(key)
        elif key == "Theta":
            idx = THETA
        elif isinstance(key, str):
            idx = bit(key)
        else:
            idx = 0
            for name in key:
                idx |= bit(name)
        if not 0 < idx < N_SUBSETS:
            msg = f"subset {key!r} is empty or outside the frame {FRAME}"
            raise MassError(msg)
        m[idx] += float(value)
    return validate_mass(m)


def vacuous(shape: tuple[int, ...] = ()) -> np.ndarray:
    """The vacuous mass (all mass on Theta), shape ``shape + (16,)``."""
    m = np.zeros((*shape, N_SUBSETS))
    m[..., THETA] = 1.0
    return m


def validate_mass(m: Any, *, name: str = "mass", atol: float = 1e-9) -> np.ndarray:
    """Check a (batch of) mass function(s) and return it as float64 ``(..., 16)``.

    Raises
    ------
    MassError
        Wrong last axis, NaN/inf, negative entries, mass on the empty set, or a
        sum further than ``atol`` from 1. Nothing is silently renormalised.
    """
    arr = np.asarray(m, dtype=np.float64)
    if arr.shape == _ONE_MASS and _is_mass(arr.tolist(), atol):
        return arr
    if arr.ndim == 0 or arr.shape[-1] != N_SUBSETS:
        msg = f"{name} must have last axis of length {N_SUBSETS}, got shape {arr.shape}"
        raise MassError(msg)
    if arr.size == 0:
        return arr
    total = arr.sum(axis=-1)
    # One cheap test for the common case; the detailed checks only name the problem.
    if arr.min() >= 0 and not arr[..., 0].any() and np.abs(total - 1.0).max() <= atol:
        return arr
    if not np.all(np.isfinite(arr)):
        msg = f"{name} contains NaN or inf"
        raise MassError(msg)
    if np.any(arr < 0):
        msg = f"{name} has negative entries (min {arr.min():.3g})"
        raise MassError(msg)
    if np.any(arr[..., 0] != 0):
        msg = (
            f"{name} puts mass on the empty set (max {arr[..., 0].max():.3g}); "
            "masses must be normalised"
        )
        raise MassError(msg)
    worst = total.flat[np.argmax(np.abs(total - 1.0))]
    msg = f"{name} must sum to 1 (within {atol}), got a sum of {worst!r}"
    raise MassError(msg)


def _is_mass(values: list[float], atol: float) -> bool:
    """Whether 16 Python floats are a normalised mass (one mass: cheaper than numpy).

    A NaN or inf makes the sum fail, so ``min`` only ever sees finite values.
    """
    return abs(sum(values) - 1.0) <= atol and min(values) >= 0.0 and values[0] == 0.0


# ------------------------------------------------------ extended-exponent arithmetic


def _to_ext(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split non-negative floats into (mantissa in [0.5, 1) or 0, int64 exponent)."""
    f, e = np.frexp(m)
    e = np.where(f > 0, e.astype(np.int64), _NEG)
    return f, e


class _Scatter:
    """A fixed source -> target map, precomputed for segment reductions.

    ``targets[k]`` is the target index of source ``k``; sources are reordered
    so that each target's sources are contiguous (``order``), and ``starts``
    marks the segments for ``np.*.reduceat``. Targets with no source stay zero.
    """

    def __init__(self, targets: np.ndarray, n_targets: int) -> None:
        targets = np.asarray(targets).ravel()
        self.n_targets = n_targets
        self.order = np.argsort(targets, kind="stable")
        sorted_t = targets[self.order]
        self.present, self.starts, self.counts = np.unique(
            sorted_t, return_index=True, return_counts=True
        )

    def sum_ext(self, f: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Extended-exponent sums of the sources of each target.

        Parameters
        ----------
        f, e : ndarray, shape (..., n_sources)
            Mantissas (>= 0) and exponents of the terms.

        Returns
        -------
        f, e : ndarray, shape (..., n_targets)
        """
        fs = f[..., self.order]
        es = np.where(fs > 0, e[..., self.order], _NEG)
        emax = np.maximum.reduceat(es, self.starts, axis=-1)
        shift = np.clip(es - np.repeat(emax, self.counts, axis=-1), _MIN_SHIFT, 0)
        sums = np.add.reduceat(np.ldexp(fs, shift), self.starts, axis=-1)
        fo, de = np.frexp(sums)
        eo = np.where(fo > 0, emax + de, _NEG)
        shape = (*f.shape[:-1], self.n_targets)
        f_out = np.zeros(shape)
        e_out = np.full(shape, _NEG, dtype=np.int64)
        f_out[..., self.present] = fo
        e_out[..., self.present] = eo
        return f_out, e_out


_BY_INTERSECTION = _Scatter(_INTER, N_SUBSETS)
#: Dubois-Prade pairwise target: a & b when non-empty, else a | b.
_BY_DP = _Scatter(np.where(_INTER != 0, _INTER, _UNION), N_SUBSETS)
#: Joint (intersection, union) state for the n-ary Dubois-Prade rule: state index
#: i * 16 + u; combining with focal set b goes to (i & b) * 16 + (u | b).
_JOINT_I = np.arange(N_SUBSETS * N_SUBSETS) // N_SUBSETS
_JOINT_U = np.arange(N_SUBSETS * N_SUBSETS) % N_SUBSETS
_BY_JOINT_STEP = _Scatter(
    (_JOINT_I[:, None] & _IDX[None, :]) * N_SUBSETS + (_JOINT_U[:, None] | _IDX[None, :]),
    N_SUBSETS * N_SUBSETS,
)
_BY_JOINT_FINAL = _Scatter(np.where(_JOINT_I != 0, _JOINT_I, _JOINT_U), N_SUBSETS)


def _outer_ext(fa, ea, fb, eb):
    """All pairwise products of two extended vectors, flattened on the last axis."""
    f = (fa[..., :, None] * fb[..., None, :]).reshape(
        *np.broadcast_shapes(fa.shape[:-1], fb.shape[:-1]), -1
    )
    e = (ea[..., :, None] + eb[..., None, :]).reshape(f.shape)
    return f, e


def _normalise_ext(f: np.ndarray, e: np.ndarray, *, keep_empty: bool = False) -> np.ndarray:
    """Plain float64 masses proportional to an extended vector, summing to 1.

    The empty set (index 0) is dropped unless ``keep_empty``. Rows that are all
    zero come back all zero (callers handle them).
    """
    if not keep_empty:
        f = f.copy()
        f[..., 0] = 0.0
        e = np.where(f > 0, e, _NEG)
    emax = np.max(np.where(f > 0, e, _NEG), axis=-1, keepdims=True)
    vals = np.ldexp(f, np.clip(e - emax, _MIN_SHIFT, 0))
    total = vals.sum(axis=-1, keepdims=True)
    return np.divide(vals, total, out=np.zeros_like(vals), where=total > 0)


def _conflict_ext(f: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Share of the empty set in an (unnormalised) extended vector: K in [0, 1]."""
    full = _normalise_ext(f, e, keep_empty=True)
    return full[..., 0]


def _check_rule(rule: str) -> None:
    if rule not in RULES:
        msg = f"unknown combination rule {rule!r}; valid: {list(RULES)}"
        raise MassError(msg)


def _conjunctive_ext(masses: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Unnormalised conjunctive (TBM) combination of all masses, extended form."""
    f, e = _to_ext(masses[0])
    for m in masses[1:]:
        fb, eb = _to_ext(m)
        f, e = _BY_INTERSECTION.sum_ext(*_outer_ext(f, e, fb, eb))
    return f, e


def _dubois_prade_ext(masses: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """n-ary Dubois-Prade rule, extended form.

    Each combination of focal sets (B_1, ..., B_n) puts its product on the
    intersection when that is non-empty, else on the union. Carrying the joint
    (intersection, union) state (256 entries) makes this exact and independent of
    the order of the views, at 4096 products per view.
    """
    if len(masses) == 2:
        fa, ea = _to_ext(masses[0])
        fb, eb = _to_ext(masses[1])
        return _BY_DP.sum_ext(*_outer_ext(fa, ea, fb, eb))
    f0, e0 = _to_ext(masses[0])
    shape = (*f0.shape[:-1], N_SUBSETS * N_SUBSETS)
    f = np.zeros(shape)
    e = np.full(shape, _NEG, dtype=np.int64)
    diag = _IDX * N_SUBSETS + _IDX
    f[..., diag] = f0
    e[..., diag] = e0
    for m in masses[1:]:
        fb, eb = _to_ext(m)
        f, e = _BY_JOINT_STEP.sum_ext(*_outer_ext(f, e, fb, eb))
    return _BY_JOINT_FINAL.sum_ext(f, e)


# ------------------------------------------------------------------- combination


def combine(m1: Any, m2: Any, *, rule: str = "dempster") -> tuple[np.ndarray, float | np.ndarray]:
    """Combine two mass functions.

    Parameters
    ----------
    m1, m2 : array_like, shape (..., 16)
        Normalised masses (broadcast against each other).
    rule : {"dempster", "yager", "dubois_prade"}
        ``"dempster"``: conjunctive combination renormalised by ``1 - K``
        (falls back to Dubois-Prade at exact total conflict, see the module
        docstring). ``"yager"``: conflicting mass goes to Theta.
        ``"dubois_prade"``: conflicting mass of each pair goes to the union of
        the pair.

    Returns
    -------
    mass : ndarray, shape (..., 16)
        Normalised combined mass (``mass[..., 0] == 0``).
    conflict : float or ndarray, shape (...)
        K, the mass the conjunctive combination puts on the empty set.
    """
    _check_rule(rule)
    a = np.asarray(m1, dtype=np.float64)
    b = np.asarray(m2, dtype=np.float64)
    if a.shape == _ONE_MASS and b.shape == _ONE_MASS:
        # The usual case: one compiled pass checks both masses and combines them.
        out, log_s, status = _pair_kernel()(a, b, _RULE_CODE[rule], _ATOL)
        if status == _PAIR_OK:
            return out, -math.expm1(log_s)
        if status == _PAIR_EXTREME:
            return _combine_pair_general(a, b, rule)
    a = validate_mass(a, name="m1")
    b = validate_mass(b, name="m2")
    if a.ndim == 1 and b.ndim == 1:
        return _combine_pair_unchecked(a, b, rule)
    shape = np.broadcast_shapes(a.shape, b.shape)
    views = np.empty((2, *shape))
    views[0] = a
    views[1] = b
    return _combine_many_unchecked(views, rule)


#: Flattened target tables of the 256 pair products (and 4096 joint-state products).
_INTER_FLAT = _INTER.ravel()
_DP_FLAT = np.where(_INTER != 0, _INTER, _UNION).ravel()
_JOINT_STEP_FLAT = (
    (_JOINT_I[:, None] & _IDX[None, :]) * N_SUBSETS + (_JOINT_U[:, None] | _IDX[None, :])
).ravel()
_JOINT_FINAL_FLAT = np.where(_JOINT_I != 0, _JOINT_I, _JOINT_U)
#: Rows combined at once in the linear path (bounds the (rows, 4096) temporaries).
_CHUNK = 2048
#: A step whose non-conflicting mass is below this is redone in extended arithmetic
#: (products smaller than 1e-308 that plain float64 flushes could then matter).
_SAFE_NONCONFLICT = 1e-200


#: Rule codes of the compiled pair kernel.
_RULE_CODE = {rule: i for i, rule in enumerate(RULES)}
_YAGER, _DUBOIS_PRADE = _RULE_CODE["yager"], _RULE_CODE["dubois_prade"]
#: Status of the compiled pair kernel: done, an input is not a valid mass, or the
#: non-conflicting mass is below :data:`_SAFE_NONCONFLICT` (the general path decides).
_PAIR_OK, _PAIR_INVALID, _PAIR_EXTREME = 0, 1, 2
#: Default tolerance of :func:`validate_mass` on the sum of a mass.
_ATOL = 1e-9


def _pair_source(a, b, rule, atol):  # pragma: no cover - runs compiled (numba)
    """Check and combine two (16,) masses in one pass (compiled by :func:`_pair_kernel`).

    Returns ``(mass, log_nonconflict, status)``. ``status`` is
    :data:`_PAIR_INVALID` when ``a`` or ``b`` is not a normalised mass within
    ``atol`` (NaN, inf, a negative entry, mass on the empty set, a sum off 1),
    :data:`_PAIR_EXTREME` when the non-conflicting mass ``1 - K`` (summed from its
    own products) is below 1e-200; the mass is then meaningless. Otherwise the
    rule's combination of the 256 products ``a[A] * b[B]`` scattered on the
    bitmask ``A & B``: Dempster's renormalised by ``1 - K``; Yager's the same
    times ``1 - K`` plus ``K`` on Theta; Dubois-Prade's with the conflicting
    products on the unions ``A | B``. ``log_nonconflict`` is ``log(1 - K)`` from
    whichever of ``K`` and ``1 - K`` is the accurate one, as in
    :func:`_conjunctive_linear`.
    """
    out = np.zeros(16)
    sum_a = 0.0
    sum_b = 0.0
    low = 0.0
    for i in range(16):
        sum_a += a[i]
        sum_b += b[i]
        low = min(low, a[i], b[i])
    # A NaN or inf fails the sums, so ``low`` is only compared when finite.
    valid = abs(sum_a - 1.0) <= atol and abs(sum_b - 1.0) <= atol
    if not (valid and low >= 0.0 and a[0] == 0.0 and b[0] == 0.0):
        return out, 0.0, _PAIR_INVALID
    k = 0.0
    s = 0.0
    for i in range(1, 16):
        ai = a[i]
        if ai == 0.0:
            continue
        for j in range(1, 16):
            p = ai * b[j]
            c = i & j
            if c:
                out[c] += p
                s += p
            else:
                k += p
                if rule == _DUBOIS_PRADE:
                    out[i | j] += p
    if not s >= _SAFE_NONCONFLICT:
        return out, 0.0, _PAIR_EXTREME
    log_s = math.log1p(-k) if k < 0.5 else math.log(s)
    if rule == _DUBOIS_PRADE:
        return out, log_s, _PAIR_OK
    for c in range(1, 16):
        out[c] /= s
    if rule == _YAGER:
        kept = math.exp(log_s)
        for c in range(1, 16):
            out[c] *= kept
        out[15] -= math.expm1(log_s)
    return out, log_s, _PAIR_OK


@functools.cache
def _pair_kernel() -> Any:
    """:func:`_pair_source` compiled by numba, on first use (importing numba takes ~1 s).

    numba because one pair in numpy is a dozen calls of about 0.5 us each
    (validation, two matrix products, renormalisation: 6-7 us), against 1.3 us
    compiled, checks included. ``cache=True`` keeps the machine code beside the
    module, so a later process loads it instead of compiling.
    """
    import numba

    return numba.njit(cache=True, nogil=True)(_pair_source)


def _combine_pair_unchecked(a: np.ndarray, b: np.ndarray, rule: str) -> tuple[np.ndarray, float]:
    """:func:`combine` of two validated (16,) float64 masses, without checks.

    The kernel for loops over masses that are already valid. When less than
    1e-200 of the mass is non-conflicting (total or extreme conflict), the pair
    goes through the general path (:func:`_combine_rows`), which is exact there.

    Returns
    -------
    mass : ndarray, shape (16,)
    conflict : float
    """
    out, log_s, status = _pair_kernel()(a, b, _RULE_CODE[rule], math.inf)
    if status == _PAIR_OK:
        return out, -math.expm1(log_s)
    return _combine_pair_general(a, b, rule)


def _combine_pair_general(a: np.ndarray, b: np.ndarray, rule: str) -> tuple[np.ndarray, float]:
    """Two validated (16,) masses through the general path (:func:`_combine_rows`)."""
    out, conflict = _combine_rows(np.stack([a, b])[:, None], rule)
    return out[0], float(conflict[0])


def _chain_unchecked(views: np.ndarray, rule: str) -> tuple[np.ndarray, float] | None:
    """Dempster or Yager combination of validated views (n, 16), one pair kernel per view.

    Dempster's rule view after view, renormalised each time as in
    :func:`_conjunctive_linear` (Yager's conflict goes to Theta at the end); None
    as soon as a step keeps less than 1e-200 of non-conflicting mass (the caller
    then takes the general path).
    """
    kernel = _pair_kernel()
    state = views[0]
    log_s = 0.0
    for m in views[1:]:
        state, step, status = kernel(state, m, 0, math.inf)
        if status != _PAIR_OK:
            return None
        log_s += step
    conflict = -math.expm1(log_s)
    if rule == "yager":
        state *= math.exp(log_s)
        state[THETA] += conflict
    return state, conflict


def _combine_many_unchecked(arr: np.ndarray, rule: str) -> tuple[np.ndarray, float | np.ndarray]:
    """:func:`combine_many` of validated float64 masses (n_views, ..., 16), without checks.

    One target's views (shape (n, 16)) are chained through the pair kernel
    (:func:`_combine_pair_unchecked`); batches, the n-ary Dubois-Prade rule of
    more than two views and steps of extreme conflict take the general path.
    """
    if arr.shape[0] == 1:
        out = arr[0].copy()
        return (out, 0.0) if out.ndim == 1 else (out, np.zeros(arr.shape[1:-1]))
    if arr.ndim == 2:
        if arr.shape[0] == 2:
            return _combine_pair_unchecked(arr[0], arr[1], rule)
        if rule != "dubois_prade":
            chained = _chain_unchecked(arr, rule)
            if chained is not None:
                return chained
    batch = arr.shape[1:-1]
    views = arr.reshape(arr.shape[0], -1, N_SUBSETS)
    rows = views.shape[1]
    out = np.empty((rows, N_SUBSETS))
    conflict = np.empty(rows)
    for start in range(0, rows, _CHUNK):
        sl = slice(start, start + _CHUNK)
        out[sl], conflict[sl] = _combine_rows(views[:, sl], rule)
    out = out.reshape(*batch, N_SUBSETS)
    conflict = conflict.reshape(batch)
    if conflict.ndim == 0:
        return out, float(conflict)
    return out, conflict


#: One-hot incidence matrices of the 256 pair products onto their 16 targets:
#: the scatter-add is then one matrix product (exact: the other terms are zeros).
_ONEHOT_INTER = (_INTER_FLAT[:, None] == _IDX[None, :]).astype(np.float64)
_ONEHOT_DP = (_DP_FLAT[:, None] == _IDX[None, :]).astype(np.float64)


def _scatter(values: np.ndarray, targets: np.ndarray, n_targets: int) -> np.ndarray:
    """Row-wise scatter-add: ``out[b, targets[k]] += values[b, k]`` with one ``np.bincount``."""
    rows = values.shape[0]
    idx = (np.arange(rows)[:, None] * n_targets + targets[None, :]).ravel()
    out = np.bincount(idx, weights=values.ravel(), minlength=rows * n_targets)
    return out.reshape(rows, n_targets)


def _scatter16(values: np.ndarray, targets: np.ndarray, onehot: np.ndarray) -> np.ndarray:
    """Scatter-add of 256 pair products onto 16 subsets.

    A product with the one-hot incidence matrix is fastest for a few rows; for
    many rows ``np.bincount`` is faster and does not depend on BLAS threads.
    """
    if values.shape[0] <= 64:
        return values @ onehot
    return _scatter(values, targets, N_SUBSETS)


def _conjunctive_linear(views: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sequential conjunctive combination in plain float64, renormalised each step.

    Parameters
    ----------
    views : ndarray, shape (n, rows, 16)

    Returns
    -------
    state : ndarray, shape (rows, 16)
        Dempster's combination (zero rows where a step had no non-conflicting mass).
    log_nonconflict : ndarray, shape (rows,)
        Sum over steps of log(1 - K_i), so that 1 - K = exp(log_nonconflict).
    min_nonconflict : ndarray, shape (rows,)
        Smallest 1 - K_i of any step (decides whether the result is trusted).
    """
    state = views[0].copy()
    rows = state.shape[0]
    log_s = np.zeros(rows)
    min_s = np.ones(rows)
    for m in views[1:]:
        prod = (state[:, :, None] * m[:, None, :]).reshape(rows, -1)
        comb = _scatter16(prod, _INTER_FLAT, _ONEHOT_INTER)
        k = comb[:, 0].copy()
        comb[:, 0] = 0.0
        s = comb.sum(axis=-1)
        np.minimum(min_s, s, out=min_s)
        pos = s > 0
        # log(1 - K_i) from whichever of K_i and 1 - K_i is the accurate one.
        small = pos & (k < 0.5)
        log_s[small] += np.log1p(-k[small])
        large = pos & ~small
        log_s[large] += np.log(s[large])
        state = np.divide(comb, s[:, None], out=np.zeros_like(comb), where=pos[:, None])
    return state, log_s, min_s


def _dubois_prade_linear(views: np.ndarray) -> np.ndarray:
    """n-ary Dubois-Prade rule in plain float64 (no normaliser, so nothing to lose).

    The joint (intersection, union) state is carried through the views (see
    :func:`_dubois_prade_ext`); mass is conserved at every step, so flushing
    products below 1e-308 costs at most that much absolute mass.
    """
    n, rows, _ = views.shape
    if n == 2:
        prod = (views[0][:, :, None] * views[1][:, None, :]).reshape(rows, -1)
        return _scatter16(prod, _DP_FLAT, _ONEHOT_DP)
    state = np.zeros((rows, N_SUBSETS * N_SUBSETS))
    state[:, _IDX * N_SUBSETS + _IDX] = views[0]
    for m in views[1:]:
        prod = (state[:, :, None] * m[:, None, :]).reshape(rows, -1)
        state = _scatter(prod, _JOINT_STEP_FLAT, N_SUBSETS * N_SUBSETS)
    out = _scatter(state, _JOINT_FINAL_FLAT, N_SUBSETS)
    return out / out.sum(axis=-1, keepdims=True)


def _combine_rows(views: np.ndarray, rule: str) -> tuple[np.ndarray, np.ndarray]:
    """Combine ``views`` of shape (n, rows, 16): fast float64 path, exact fallback."""
    state, log_s, min_s = _conjunctive_linear(views)
    conflict = -np.expm1(log_s)
    if rule == "dubois_prade":
        out = _dubois_prade_linear(views)
    elif rule == "yager":
        out = state * np.exp(log_s)[:, None]
        out[:, THETA] += conflict
    else:
        out = state
    redo = np.flatnonzero(min_s < _SAFE_NONCONFLICT)
    if redo.size:
        sub = [v[redo] for v in views]
        f, e = _conjunctive_ext(sub)
        conflict[redo] = _conflict_ext(f, e)
        if rule == "yager":
            full = _normalise_ext(f, e, keep_empty=True)
            full[:, THETA] += full[:, 0]
            full[:, 0] = 0.0
            out[redo] = full
        elif rule == "dempster":
            exact = _normalise_ext(f, e)
            total = ~np.any(f[:, 1:] > 0, axis=-1)
            if np.any(total):
                exact[total] = _normalise_ext(*_dubois_prade_ext([v[total] for v in sub]))
                conflict[redo[total]] = 1.0
            out[redo] = exact
    return out, conflict


def combine_many(masses: Any, *, rule: str = "dempster") -> tuple[np.ndarray, float | np.ndarray]:
    """Combine any number of views' mass functions.

    Parameters
    ----------
    masses : array_like, shape (n_views, ..., 16) or sequence of (16,) arrays
        Normalised masses; ``n_views >= 1``.
    rule : {"dempster", "yager", "dubois_prade"}
        As in :func:`combine`, applied as the n-ary rule: Dempster is the
        conjunctive combination of all views normalised once; Yager puts the total
        conflict of all views on Theta; Dubois-Prade puts the product of every
        conflicting combination of focal sets on their union. All three results
        are independent of the order of the views (beyond rounding, ~1e-15).

    Returns
    -------
    mass : ndarray, shape (..., 16)
    conflict : float or ndarray, shape (...)
        Total conflict K of the conjunctive combination of all views
        (``1 - prod(1 - K_i)`` over sequential steps).

    Notes
    -----
    Two paths give the same result. The fast one multiplies in plain float64,
    scattering the 256 products of each step with one ``np.bincount`` and
    renormalising after every view (Dempster's rule is associative, so this is
    the n-ary rule); it is trusted when every step keeps a non-conflicting mass
    of at least 1e-200, since all it can lose are products below 1e-308. Rows
    where some step conflicts more are recomputed in the extended-exponent
    arithmetic of the module docstring, which also detects exact total conflict.
    Cost: O(n_views * 256) per row for Dempster and Yager, O(n_views * 4096)
    for Dubois-Prade (and for Dempster's fallback at total conflict).

    Examples
    --------
    Two views that both support the cylinder, one also the clutter: the conflict is
    the product of the cylinder and clutter masses, 0.6 x 0.3.

    >>> a = mass_from_dict({"cylinder": 0.6, "Theta": 0.4})
    >>> b = mass_from_dict({"cylinder": 0.5, "clutter": 0.3, "Theta": 0.2})
    >>> m, conflict = combine_many([a, b])
    >>> conflict
    0.18
    >>> str(decide(m)), singleton_beliefs(m).round(4).tolist()
    ('cylinder', [0.7561, 0.0, 0.0, 0.1463])

    A batch: views on the first axis, then one row per target, one conflict each.

    >>> m, conflict = combine_many(np.stack([np.stack([a, b]), np.stack([b, a])]))
    >>> m.shape, conflict.tolist()
    ((2, 16), [0.18, 0.18])
    """
    _check_rule(rule)
    arr = validate_mass(masses, name="masses")
    if arr.ndim < 2 or arr.shape[0] < 1:
        msg = f"masses must have shape (n_views, ..., 16) with n_views >= 1, got {arr.shape}"
        raise MassError(msg)
    return _combine_many_unchecked(arr, rule)


def discount(m: Any, reliability: Any) -> np.ndarray:
    """Shafer's reliability discounting: ``alpha * m`` plus ``1 - alpha`` on Theta.

    Parameters
    ----------
    m : array_like, shape (..., 16)
    reliability : float or array_like broadcastable to ``m.shape[:-1]``
        alpha in [0, 1]; 1 keeps ``m``, 0 gives the vacuous mass.

    Returns
    -------
    ndarray, shape (..., 16)
    """
    arr = validate_mass(m)
    if arr.ndim == 1 and isinstance(reliability, (float, int, np.floating, np.integer)):
        alpha = float(reliability)  # one mass, one reliability: no array checks
        if not 0.0 <= alpha <= 1.0:
            msg = f"reliability must be in [0, 1], got {reliability!r}"
            raise MassError(msg)
        out = arr * alpha
        out[THETA] += 1.0 - alpha
        return out
    alpha = np.asarray(reliability, dtype=np.float64)
    if not np.all(np.isfinite(alpha)) or np.any((alpha < 0) | (alpha > 1)):
        msg = f"reliability must be in [0, 1], got {reliability!r}"
        raise MassError(msg)
    out = arr * alpha[..., None]
    out[..., THETA] += 1.0 - alpha
    return out


# ------------------------------------------------------------ belief functions


def belief(m: Any) -> np.ndarray:
    """Bel(A) = sum of m(B) over non-empty B subset of A, for all 16 A; shape (..., 16)."""
    return np.dot(validate_mass(m), _BELIEF_TABLE)


def plausibility(m: Any) -> np.ndarray:
    """Pl(A) = sum of m(B) over B meeting A, for all 16 A; shape (..., 16)."""
    return np.dot(validate_mass(m), _PLAUSIBILITY_TABLE)


def pignistic(m: Any) -> np.ndarray:
    """Smets' pignistic probability over :data:`FRAME`; shape (..., 4), sums to 1."""
    return np.dot(validate_mass(m), _PIGNISTIC)


def decide(m: Any) -> str | np.ndarray:
    """Class of maximum belief over the singletons (the paper's decision rule).

    Ties in belief (e.g. the vacuous mass, where every singleton has belief 0)
    are broken by the pignistic probability, then by :data:`FRAME` order.

    Returns
    -------
    str for a single mass, else an ndarray of str with shape ``m.shape[:-1]``.
    """
    return _decide_unchecked(validate_mass(m))


def _decide_unchecked(arr: np.ndarray) -> str | np.ndarray:
    """:func:`decide` of validated float64 masses (..., 16), without checks."""
    table = np.dot(arr, _DECIDE_TABLE)
    # Lexicographic (belief, then pignistic): beliefs within 1e-12 of the
    # largest count as tied.
    if table.ndim == 1:  # one mass: the same rule on Python floats
        values = table.tolist()
        bel, bet = values[:4], values[4:]
        top = max(bel) - 1e-12
        key = [p if b >= top else -1.0 for b, p in zip(bel, bet, strict=True)]
        return FRAME[key.index(max(key))]
    bel, bet = table[..., :4], table[..., 4:]
    tied = bel >= bel.max(axis=-1, keepdims=True) - 1e-12
    key = np.where(tied, bet, -1.0)
    return np.asarray(FRAME)[np.argmax(key, axis=-1)]


# ---------------------------------------------------------------- mass assignment


def validate_mass_parameters(
    *,
    clutter_threshold: float = 0.18,
    ignorance: float = 0.1,
    sphere_cone_ambiguity: float = 1.0 / 3.0,
) -> None:
    """Check the keywords of :func:`mass_from_memberships` (which calls this first).

    Parameters
    ----------
    clutter_threshold, ignorance, sphere_cone_ambiguity : float
        As in :func:`mass_from_memberships`.

    Raises
    ------
    MassError
        When ``clutter_threshold`` is not in (0, 1], ``ignorance`` not finite and
        >= 0, or ``sphere_cone_ambiguity`` not in [0, 1] (or one is not a number).
    """
    values = {
        "clutter_threshold": clutter_threshold,
        "ignorance": ignorance,
        "sphere_cone_ambiguity": sphere_cone_ambiguity,
    }
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
            msg = f"{name} must be a number, got {value!r}"
            raise MassError(msg)
    if not 0.0 < clutter_threshold <= 1.0:
        msg = f"clutter_threshold must be in (0, 1], got {clutter_threshold!r}"
        raise MassError(msg)
    if not (np.isfinite(ignorance) and ignorance >= 0.0):
        msg = f"ignorance must be finite and >= 0, got {ignorance!r}"
        raise MassError(msg)
    if not 0.0 <= sphere_cone_ambiguity <= 1.0:
        msg = f"sphere_cone_ambiguity must be in [0, 1], got {sphere_cone_ambiguity!r}"
        raise MassError(msg)


def mass_from_memberships(
    omega_cyl: Any,
    omega_sph: Any,
    omega_cone: Any,
    *,
    clutter_threshold: float = 0.18,
    ignorance: float = 0.1,
    sphere_cone_ambiguity: float = 1.0 / 3.0,
) -> np.ndarray:
    r"""Mass function of one view from its class memberships.

    Parameters
    ----------
    omega_cyl, omega_sph, omega_cone : float or array_like
        Final memberships omega_final in [0, 1] of the cylinder, sphere and
        cone classes (broadcast together).
    clutter_threshold : float, default 0.18
        t in (0, 1]: the best-class membership at or below which the view is
        fully clutter-like (the paper's clutter threshold). Raising it calls more
        views clutter.
    ignorance : float, default 0.1
        Raw mass kept on Theta, >= 0. It keeps every class plausible in every
        view, so that fusing views with Dempster's rule never meets total
        conflict because one view ruled a class out.
    sphere_cone_ambiguity : float, default 1/3
        kappa in [0, 1]: the share of the sphere/cone overlap
        ``min(omega_sph, omega_cone)`` that the sphere's match hands to the union
        {sphere, cone}.

    Returns
    -------
    ndarray, shape (..., 16)
        Normalised masses on {cylinder}, {sphere}, {cone}, {clutter},
        {sphere, cone} and Theta.

    Notes
    -----
    **Derivation.** The view's evidence is written as raw (unnormalised) support
    for each focal element and then normalised to sum to 1, the way fuzzy
    memberships are turned into masses in Bloch (1996, the paper's ref. [2]):

    - cylinder: ``omega_cyl``; cone: ``omega_cone``;
    - sphere: ``omega_sph - kappa * min(omega_sph, omega_cone)``;
    - {sphere, cone}: ``kappa * min(omega_sph, omega_cone)``;
    - clutter: ``omega_clutter = min(1, t / max(omega))``;
    - Theta: ``ignorance``.

    *The clutter membership* is a complement of the best shape fit governed by
    the threshold t: it is 1 when nothing fits better than t, and falls as
    ``t / omega_max`` as the best fit improves, down to t for a perfect fit (a
    perfect fit still leaves the doubt that mine-like clutter, which the paper
    stresses exists, looks exactly like a mine). For a view where one class j
    fits, Bel(j) > Bel(clutter) exactly when ``omega_j > sqrt(t)`` (0.42 for
    t = 0.18), so t moves the mine/clutter boundary monotonically, as the
    paper's Figure 7 sweep requires.

    *The sphere/cone tie.* A sphere's silhouette is one shape whose
    height-to-width ratio burial can set anywhere in (0, 1]; the paper's cone
    (top radius 0.5 x base, height 0.8 x base) is a fixed shape with ratio 0.4.
    A sphere of suitable radius and burial therefore casts nearly the shadow of
    any such cone, while the cone family reproduces a sphere's shadow only at one
    burial. So a good sphere match is expected for a cone and is less diagnostic
    than a good cone match. When both fit, the part of the sphere's support that
    the cone fit explains (``min(omega_sph, omega_cone)``, scaled by kappa) is
    support for {sphere, cone}, not for the sphere; the cone's support stays
    specific. This is a general rule for all memberships: with
    ``omega_cone = 0`` the sphere keeps its full support, and the tie between
    equal memberships goes to the cone for any kappa > 0. The default kappa =
    1/3 is calibrated on the one published example: it gives the paper's
    Bel(sph)/Bel(cone) ratio 0.303/0.45 = 0.67 = 1 - kappa for its cone row.

    The union gets no belief of its own on the singletons, but it counts in
    Pl(sphere), Pl(cone) and in Bel({sphere, cone}), and in multi-view fusion a
    later view that separates sphere from cone turns it into singleton belief.

    **Table 1 of the paper** (t = 0.18, defaults above; printed by
    ``tests/mlo/test_evidence.py::test_table1_beliefs_printed`` and
    ``python -m benchmarks evidence``)::

        row       omega (cyl/sph/cone)   ours: Bel(cyl, sph, cone, clutter)   paper
        cylinder  0.84 / 0 / 0           0.728, 0,     0,     0.186            0.71, 0, 0, 0.2
        sphere    0    / 1 / 0           0,     0.781, 0,     0.141            0, 0.833, 0, 0.083
        cone      0    / 1 / 1           0,     0.292, 0.439, 0.079            0, 0.303, 0.45, 0.045
        clutter   0.4  / 0 / 0           0.421, 0,     0,     0.474            0.42, 0, 0, 0.46

    All four decisions match. Differences: the paper's perfect fits (sphere and
    cone rows) carry a raw clutter support of about 0.1 (its beliefs give
    clutter/sphere = 0.083/0.833 and clutter/cone = 0.045/0.45), while its
    imperfect fits carry more (about 0.24 at 0.84 and 0.44 at 0.4); a single
    hyperbola ``t / omega`` fits the imperfect rows (0.214, 0.45) and gives 0.18,
    not 0.1, at a perfect fit, which lowers our sphere and cone beliefs by 0.05
    and raises clutter by 0.03-0.06. The paper does not publish its formula and
    its four rows cannot all be matched by one monotone clutter support (the
    row at omega = 0.4 has Bel(cyl) = 0.42 > omega, the row at 0.84 has 0.71 <
    omega), so we keep the principled rule and accept these differences.
    """
    validate_mass_parameters(
        clutter_threshold=clutter_threshold,
        ignorance=ignorance,
        sphere_cone_ambiguity=sphere_cone_ambiguity,
    )
    t = float(clutter_threshold)
    kappa = float(sphere_cone_ambiguity)
    omegas = np.broadcast_arrays(
        *(np.asarray(w, dtype=np.float64) for w in (omega_cyl, omega_sph, omega_cone))
    )
    for name, w in zip(("omega_cyl", "omega_sph", "omega_cone"), omegas, strict=True):
        if not np.all(np.isfinite(w)) or np.any((w < 0) | (w > 1)):
            msg = f"{name} must be in [0, 1] (finite), got {w!r}"
            raise MassError(msg)
    w_cyl, w_sph, w_cone = omegas
    w_max = np.maximum(np.maximum(w_cyl, w_sph), w_cone)
    # min(1, t / w_max) without dividing by zero: w_max <= t means fully clutter.
    w_clutter = np.divide(t, w_max, out=np.ones_like(w_max), where=w_max > t)
    shared = kappa * np.minimum(w_sph, w_cone)
    raw = np.zeros((*w_max.shape, N_SUBSETS))
    raw[..., _BIT["cylinder"]] = w_cyl
    raw[..., _BIT["sphere"]] = w_sph - shared
    raw[..., _BIT["cone"]] = w_cone
    raw[..., SPHERE_CONE] = shared
    raw[..., _BIT["clutter"]] = w_clutter
    raw[..., THETA] = ignorance
    # The sum is >= w_clutter + w_max >= t > 0: never a division by zero.
    return raw / raw.sum(axis=-1, keepdims=True)


def table1_rows() -> list[tuple[str, tuple[float, float, float], tuple[float, ...]]]:
    """The paper's Table 1: (object type, memberships, paper's beliefs cyl/sph/cone/clutter)."""
    return [
        ("cylinder", (0.84, 0.0, 0.0), (0.71, 0.0, 0.0, 0.2)),
        ("sphere", (0.0, 1.0, 0.0), (0.0, 0.833, 0.0, 0.083)),
        ("cone", (0.0, 1.0, 1.0), (0.0, 0.303, 0.45, 0.045)),
        ("clutter", (0.4, 0.0, 0.0), (0.42, 0.0, 0.0, 0.46)),
    ]


def singleton_beliefs(m: Any) -> np.ndarray:
    """Belief of each class of :data:`FRAME`; shape (..., 4)."""
    return np.dot(validate_mass(m), _SINGLETON_BELIEF)


def singleton_plausibilities(m: Any) -> np.ndarray:
    """Plausibility of each class of :data:`FRAME`; shape (..., 4)."""
    return np.dot(validate_mass(m), _SINGLETON_PLAUSIBILITY)
