"""The snakes' descents compiled (numba): :mod:`mlo.extract.snakes`'s numpy kernel, loop for loop.

Why numba: a descent step scores a few hundred moves, each an O(1) look-up in the
row cumulative sums; numpy pays about a microsecond per call on arrays of a few tens
of rows, so that the snakes of one contact cost 20-30 ms, almost all of it call
overhead, and on a rock outcrop (hundreds of candidates per leg) they were most of a
run's time. Compiled, the same loops take a few hundred microseconds. The loops are
sequential (each accepted move changes the next one's score), which numpy cannot
express without its per-call cost. ``cache=True`` keeps the machine code beside this
module, so that later processes (every dask worker) load it instead of compiling;
``nogil=True`` lets threads run snakes side by side.

Same results, bit for bit: every sum, product and comparison is the numpy kernel's,
in the same order. Sums over rows replicate numpy's pairwise summation
(:func:`_pairwise`, ``numpy/_core/src/umath/loops_utils.h.src``), sums of at most 5
values are sequential as numpy's are, and ``math.log`` is the C library's, as
numpy's float64 ``log`` is on machines without AVX-512 (``tests/mlo/test_snake_kernel.py``
compares both kernels on simulated snippets, states and whole legs).

Only :mod:`mlo.extract.snakes` imports this module (lazily: importing numba takes
about a second).
"""

from __future__ import annotations

import math

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True)

#: numpy's pairwise-summation block (``PW_BLOCKSIZE``).
_PW_BLOCK = 128
#: Task stack of :func:`_pairwise`: 2 tasks per halving, at most 62 halvings.
_STACK = 128


@_jit
def _block_sum(a, lo, n):  # pragma: no cover - runs compiled
    """numpy's pairwise sum of ``a[lo:lo + n]`` for ``n <= 128`` (no split)."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    stop = n - n % 8
    while i < stop:
        b = lo + i
        r0 += a[b]
        r1 += a[b + 1]
        r2 += a[b + 2]
        r3 += a[b + 3]
        r4 += a[b + 4]
        r5 += a[b + 5]
        r6 += a[b + 6]
        r7 += a[b + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@_jit
def _pairwise(a, lo, n):  # pragma: no cover - runs compiled
    """``a[lo:lo + n].sum()`` as numpy computes it (pairwise, 8 accumulators).

    numpy splits a run longer than 128 in two (the first half a multiple of 8) and
    adds the halves' sums; here with an explicit stack (a recursive function would
    not load from numba's cache).
    """
    if n <= _PW_BLOCK:
        return _block_sum(a, lo, n)
    # Tasks (start, length, combine?) and the values computed so far.
    t_lo = np.empty(_STACK, dtype=np.int64)
    t_n = np.empty(_STACK, dtype=np.int64)
    t_add = np.empty(_STACK, dtype=np.bool_)
    vals = np.empty(_STACK)
    nt = 1
    nv = 0
    t_lo[0], t_n[0], t_add[0] = lo, n, False
    while nt:
        nt -= 1
        if t_add[nt]:
            nv -= 1
            vals[nv - 1] = vals[nv - 1] + vals[nv]
            continue
        start, length = t_lo[nt], t_n[nt]
        if length <= _PW_BLOCK:
            vals[nv] = _block_sum(a, start, length)
            nv += 1
            continue
        n2 = length // 2
        n2 -= n2 % 8
        # Popped in turn: the first half, the second, then their sum.
        t_lo[nt], t_n[nt], t_add[nt] = 0, 0, True
        t_lo[nt + 1], t_n[nt + 1], t_add[nt + 1] = start + n2, length - n2, False
        t_lo[nt + 2], t_n[nt + 2], t_add[nt + 2] = start, n2, False
        nt += 3
    return vals[0]


@_jit
def _xlogm(n, s):  # pragma: no cover - runs compiled
    """``N log(mean)``, 0 for an empty region, the mean floored at 1e-12."""
    if n > 0:
        return n * math.log(max(s / n, 1e-12))
    return 0.0


@_jit
def _j(ts, tn, pressure, sh, nh, ss, ns):  # pragma: no cover - runs compiled
    """``_Energy.j_of`` (criterion and balloon) of the region sums."""
    sb = ts - sh - ss
    nb = tn - nh - ns
    j = _xlogm(nh, sh) + _xlogm(ns, ss) + _xlogm(nb, sb)
    if pressure == 0.0:
        return j
    ratio = (ss / max(ns, 1.0)) / max(sb / max(nb, 1.0), 1e-12)
    weight = min(max((0.7 - ratio) / 0.5, 0.0), 1.0)
    return j - pressure * weight * ns


@_jit
def _rv(c, r, a, b):  # pragma: no cover - runs compiled
    """Row ``r``'s sum of ``[a, b)`` from its cumulative sums (columns clipped)."""
    n = c.shape[1] - 1
    a = min(max(a, 0), n)
    b = min(max(b, 0), n)
    return c[r, b] - c[r, a]


@_jit
def _sum_rows(c, lo, hi, x0, x1, buf):  # pragma: no cover - runs compiled
    """Sum over rows ``lo <= r < hi`` of the intervals ``[x0[r], x1[r])`` (pairwise)."""
    n = hi - lo
    for i in range(n):
        buf[i] = _rv(c, lo + i, x0[lo + i], x1[lo + i])
    return _pairwise(buf, 0, n)


@_jit
def _abs_diff_sum(x, lo, hi):  # pragma: no cover - runs compiled
    """``|diff(x[lo:hi])|.sum()`` (an integer)."""
    total = 0
    for r in range(lo + 1, hi):
        total += abs(x[r] - x[r - 1])
    return total


@_jit
def _smooth_of(smooth, r0, r1, h0, h1, s0, s1):  # pragma: no cover - runs compiled
    """``_Energy.smooth_of``: the four boundaries' first-difference penalty."""
    if r1 - r0 < 2:
        return 0.0
    total = (
        _abs_diff_sum(h0, r0, r1)
        + _abs_diff_sum(h1, r0, r1)
        + _abs_diff_sum(s0, r0, r1)
        + _abs_diff_sum(s1, r0, r1)
    )
    return smooth * float(total)


@_jit
def _totals(p, q, r0, r1, h0, h1, s0, s1, buf):  # pragma: no cover - runs compiled
    """``_Energy.totals``: region sums and pixel counts of the highlight and shadow."""
    sh = _sum_rows(p, r0, r1, h0, h1, buf)
    nh = _sum_rows(q, r0, r1, h0, h1, buf)
    ss = _sum_rows(p, r0, r1, s0, s1, buf)
    ns = _sum_rows(q, r0, r1, s0, s1, buf)
    return sh, nh, ss, ns


@_jit
def _energy(p, q, ts, tn, smooth, pressure, r0, r1, h0, h1, s0, s1, buf):  # pragma: no cover
    """``_Energy.energy`` of a state."""
    sh, nh, ss, ns = _totals(p, q, r0, r1, h0, h1, s0, s1, buf)
    return _j(ts, tn, pressure, sh, nh, ss, ns) + _smooth_of(smooth, r0, r1, h0, h1, s0, s1)


@_jit
def _apply_move(steps, m, r, h0, h1, s0, s1, sign):  # pragma: no cover - runs compiled
    """Move ``m`` on row ``r`` (``sign`` -1 undoes it)."""
    h0[r] += sign * steps[m, 0]
    h1[r] += sign * steps[m, 1]
    s0[r] += sign * steps[m, 2]
    s1[r] += sign * steps[m, 3]


@_jit
def _interval_step(
    p, q, ts, tn, smooth, pressure, gap_px, cap_sh, r0, r1, h0, h1, s0, s1, steps, buf
):  # pragma: no cover - runs compiled
    """``snakes._interval_step`` in place: returns ``(energy, moved)``."""
    n_rows = p.shape[0]
    n_cols = p.shape[1] - 1
    sh, nh, ss, ns = _totals(p, q, r0, r1, h0, h1, s0, s1, buf)
    tj = _j(ts, tn, pressure, sh, nh, ss, ns)
    e_now = tj + _smooth_of(smooth, r0, r1, h0, h1, s0, s1)
    n = r1 - r0
    n_moves = steps.shape[0]
    best_d = np.zeros(n)
    best_m = np.full(n, -1, dtype=np.int64)
    cur = np.empty(4, dtype=np.int64)
    new = np.empty(4, dtype=np.int64)
    nbu = np.empty(4, dtype=np.int64)
    nbd = np.empty(4, dtype=np.int64)
    for i in range(n):
        r = r0 + i
        has_up = r - 1 >= r0
        has_dn = r + 1 < r1
        up = max(r - 1, 0)
        dn = min(r + 1, n_rows - 1)
        cur[0], cur[1], cur[2], cur[3] = h0[r], h1[r], s0[r], s1[r]
        nbu[0], nbu[1], nbu[2], nbu[3] = h0[up], h1[up], s0[up], s1[up]
        nbd[0], nbd[1], nbd[2], nbd[3] = h0[dn], h1[dn], s0[dn], s1[dn]
        chs = _rv(p, r, cur[0], cur[1])
        chn = _rv(q, r, cur[0], cur[1])
        css = _rv(p, r, cur[2], cur[3])
        csn = _rv(q, r, cur[2], cur[3])
        for m in range(n_moves):
            for k in range(4):
                new[k] = cur[k] + steps[m, k]
            a0, a1, b0, b1 = new[0], new[1], new[2], new[3]
            ok = (
                a0 >= 0
                and a0 <= a1
                and a1 <= b0
                and b0 <= a1 + gap_px
                and b0 < b1
                and b1 <= n_cols
                and b1 - b0 <= cap_sh
            )
            if not ok:
                continue  # delta inf: never better
            j_new = _j(
                ts,
                tn,
                pressure,
                sh - chs + _rv(p, r, a0, a1),
                nh - chn + _rv(q, r, a0, a1),
                ss - css + _rv(p, r, b0, b1),
                ns - csn + _rv(q, r, b0, b1),
            )
            dsm = 0.0
            for k in range(4):
                d_up = abs(new[k] - nbu[k]) - abs(cur[k] - nbu[k]) if has_up else 0
                d_dn = abs(new[k] - nbd[k]) - abs(cur[k] - nbd[k]) if has_dn else 0
                dsm = dsm + smooth * float(d_up + d_dn)
            delta = j_new - tj + dsm
            if delta < best_d[i] - 1e-9:
                best_d[i] = delta
                best_m[i] = m
    moved = False
    for parity in range(2):
        any_sel = False
        for i in range(n):
            if best_m[i] >= 0 and (r0 + i) % 2 == parity:
                any_sel = True
                _apply_move(steps, best_m[i], r0 + i, h0, h1, s0, s1, 1)
        if not any_sel:
            continue
        e_t = _energy(p, q, ts, tn, smooth, pressure, r0, r1, h0, h1, s0, s1, buf)
        if e_t < e_now - 1e-9:
            e_now = e_t
            moved = True
        else:
            for i in range(n):
                if best_m[i] >= 0 and (r0 + i) % 2 == parity:
                    _apply_move(steps, best_m[i], r0 + i, h0, h1, s0, s1, -1)
    if not moved:
        i_best = -1
        for i in range(n):
            if best_m[i] >= 0 and (i_best < 0 or best_d[i] < best_d[i_best]):
                i_best = i
        if i_best >= 0:
            # np.argmin(best_d): rows without a move hold 0, above any improving one.
            _apply_move(steps, best_m[i_best], r0 + i_best, h0, h1, s0, s1, 1)
            e_t = _energy(p, q, ts, tn, smooth, pressure, r0, r1, h0, h1, s0, s1, buf)
            if e_t < e_now - 1e-9:
                e_now = e_t
                moved = True
            else:
                _apply_move(steps, best_m[i_best], r0 + i_best, h0, h1, s0, s1, -1)
    return e_now, moved


@_jit
def _extent_step(
    p,
    q,
    ts,
    tn,
    smooth,
    pressure,
    cap_rows,
    grow_shift,
    highlight_support,
    e_now,
    r0,
    r1,
    h0,
    h1,
    s0,
    s1,
    buf,
):  # pragma: no cover - runs compiled
    """``snakes._extent_step`` in place: returns ``(r0, r1, energy, grown)``."""
    n_rows = p.shape[0]
    n_cols = p.shape[1] - 1
    sh, nh, ss, ns = _totals(p, q, r0, r1, h0, h1, s0, s1, buf)
    j_now = _j(ts, tn, pressure, sh, nh, ss, ns)
    n_act = r1 - r0
    n_back = tn - nh - ns
    m_back = (ts - sh - ss) / n_back if n_back > 0 else 0.0
    m_high = sh / nh if nh > 0 else 0.0
    support = highlight_support and m_high > m_back and m_back > 0
    support_level = (
        math.log(m_high / m_back) / (1.0 / m_back - 1.0 / m_high) if support else math.inf
    )
    has_best = False
    best_e = 0.0
    best_top = False
    best_k = 0
    best_offs = np.zeros(5, dtype=np.int64)
    base = np.zeros(5, dtype=np.int64)
    offs = np.zeros(5, dtype=np.int64)
    for ki in range(3):
        k = 2 * ki + 1  # 1, 3, 5 rows
        if n_act + k > cap_rows:
            break
        for end in range(2):
            top = end == 0
            if (top and r0 - k < 0) or ((not top) and r1 + k > n_rows):
                continue
            ref = r0 if top else r1 - 1
            step = -1 if top else 1
            span = min(4, n_act - 1)
            inner = ref - step * span
            slope = (h1[ref] - h1[inner]) / span if span > 0 else 0.0
            for jj in range(k):
                base[jj] = np.int64(np.rint(slope * (jj + 1)))
            for shift in range(-grow_shift, grow_shift + 1):
                lo_h = n_cols + 1
                hi_s = -1
                for jj in range(k):
                    offs[jj] = base[jj] + shift
                    lo_h = min(lo_h, h0[ref] + offs[jj])
                    hi_s = max(hi_s, s1[ref] + offs[jj])
                if not (lo_h >= 0 and hi_s <= n_cols):
                    continue
                ah = 0.0
                an = 0.0
                bs = 0.0
                bn = 0.0
                moved_px = 0
                prev = 0
                for jj in range(k):
                    row = ref + step * (jj + 1)
                    o = offs[jj]
                    ah += _rv(p, row, h0[ref] + o, h1[ref] + o)
                    an += _rv(q, row, h0[ref] + o, h1[ref] + o)
                    bs += _rv(p, row, s0[ref] + o, s1[ref] + o)
                    bn += _rv(q, row, s0[ref] + o, s1[ref] + o)
                    moved_px += abs(o - prev)
                    prev = o
                if support and not (an > 0 and ah > support_level * an):
                    continue
                j_t = _j(ts, tn, pressure, sh + ah, nh + an, ss + bs, ns + bn)
                e_t = e_now + (j_t - j_now) + smooth * 4.0 * float(moved_px)
                if not has_best or e_t < best_e:
                    has_best = True
                    best_e = e_t
                    best_top = top
                    best_k = k
                    for jj in range(k):
                        best_offs[jj] = offs[jj]
    if n_act > 1:
        for end in range(2):
            top = end == 0
            r_out = r0 if top else r1 - 1
            r_in = r_out + (1 if top else -1)
            ah = _rv(p, r_out, h0[r_out], h1[r_out])
            an = _rv(q, r_out, h0[r_out], h1[r_out])
            bs = _rv(p, r_out, s0[r_out], s1[r_out])
            bn = _rv(q, r_out, s0[r_out], s1[r_out])
            j_t = _j(ts, tn, pressure, sh - ah, nh - an, ss - bs, ns - bn)
            moved_px = (
                abs(h0[r_out] - h0[r_in])
                + abs(h1[r_out] - h1[r_in])
                + abs(s0[r_out] - s0[r_in])
                + abs(s1[r_out] - s1[r_in])
            )
            e_t = e_now + (j_t - j_now) + -smooth * float(moved_px)
            if not has_best or e_t < best_e:
                has_best = True
                best_e = e_t
                best_top = top
                best_k = -1
    if not has_best or not best_e < e_now - 1e-9:
        return r0, r1, e_now, False
    if best_k < 0:
        if best_top:
            r0 += 1
        else:
            r1 -= 1
    else:
        ref = r0 if best_top else r1 - 1
        step = -1 if best_top else 1
        for jj in range(best_k):
            row = ref + step * (jj + 1)
            o = best_offs[jj]
            h0[row] = h0[ref] + o
            h1[row] = h1[ref] + o
            s0[row] = s0[ref] + o
            s1[row] = s1[ref] + o
        if best_top:
            r0 -= best_k
        else:
            r1 += best_k
    e = _energy(p, q, ts, tn, smooth, pressure, r0, r1, h0, h1, s0, s1, buf)
    return r0, r1, e, True


@_jit
def _cumsums(img):  # pragma: no cover - runs compiled
    """``_Energy``'s row cumulative sums (NaN as 0; valid pixels) and their totals."""
    n_rows, n_cols = img.shape
    p = np.zeros((n_rows, n_cols + 1))
    q = np.zeros((n_rows, n_cols + 1))
    for r in range(n_rows):
        acc = 0.0
        cnt = 0.0
        for c in range(n_cols):
            x = img[r, c]
            if np.isfinite(x):
                acc += x
                cnt += 1.0
            else:
                acc += 0.0
            p[r, c + 1] = acc
            q[r, c + 1] = cnt
    last_p = np.empty(n_rows)
    last_q = np.empty(n_rows)
    for r in range(n_rows):
        last_p[r] = p[r, n_cols]
        last_q[r] = q[r, n_cols]
    return p, q, _pairwise(last_p, 0, n_rows), _pairwise(last_q, 0, n_rows)


@_jit
def descend(
    img,
    smooth,
    pressure,
    gap_px,
    cap_rows,
    cap_sh,
    grow_shift,
    highlight_support,
    max_iter,
    r0,
    r1,
    h0,
    h1,
    s0,
    s1,
    steps,
):  # pragma: no cover - runs compiled
    """The loop of :func:`mlo.extract.snakes.cooperating_snakes`, in place on the intervals.

    Parameters
    ----------
    img : ndarray of float64, shape (n_rows, n_cols)
        The snippet, NaN = no data.
    smooth, pressure : float
    gap_px, cap_rows, cap_sh, grow_shift : int
    highlight_support : bool
    max_iter : int
    r0, r1 : int
    h0, h1, s0, s1 : ndarray of int64, shape (n_rows,)
        Modified in place.
    steps : ndarray of int64, shape (n_moves, 4)
        The interval moves' steps of each boundary.

    Returns
    -------
    r0, r1, iterations : int
    converged : bool
    energy0, energy : float
        The energy of the initial and of the final state.
    sh, nh, ss, ns, sb, nb : float
        The final regions' sums and pixel counts (highlight, shadow, background).
    """
    p, q, ts, tn = _cumsums(img)
    buf = np.empty(p.shape[0])
    energy0 = _energy(p, q, ts, tn, smooth, pressure, r0, r1, h0, h1, s0, s1, buf)
    converged = False
    iterations = 0
    for _ in range(max_iter):
        iterations += 1
        e_now, moved = _interval_step(
            p, q, ts, tn, smooth, pressure, gap_px, cap_sh, r0, r1, h0, h1, s0, s1, steps, buf
        )
        r0, r1, e_now, grown = _extent_step(
            p,
            q,
            ts,
            tn,
            smooth,
            pressure,
            cap_rows,
            grow_shift,
            highlight_support,
            e_now,
            r0,
            r1,
            h0,
            h1,
            s0,
            s1,
            buf,
        )
        if not (moved or grown):
            converged = True
            break
    energy = _energy(p, q, ts, tn, smooth, pressure, r0, r1, h0, h1, s0, s1, buf)
    sh, nh, ss, ns = _totals(p, q, r0, r1, h0, h1, s0, s1, buf)
    return (
        r0,
        r1,
        iterations,
        converged,
        energy0,
        energy,
        sh,
        nh,
        ss,
        ns,
        ts - sh - ss,
        tn - nh - ns,
    )


@_jit
def _shadow_step(m):  # pragma: no cover - runs compiled
    """Step of shadow move ``m`` (``snakes._SHADOW_MOVES``: s0 then s1, by -2, -1, 1, 2)."""
    d = m % 4 - 2
    return d if d < 0 else d + 1


@_jit
def _shadow_smooth(smooth, a, b, s0, s1):  # pragma: no cover - runs compiled
    """``snakes._shadow_smooth`` over rows ``a <= r < b``."""
    if b - a < 2:
        return 0.0
    return smooth * float(_abs_diff_sum(s0, a, b) + _abs_diff_sum(s1, a, b))


@_jit
def _shadow_grow_trials(
    p,
    q,
    ts,
    tn,
    pressure,
    sh,
    nh,
    ss,
    ns,
    j_now,
    smooth,
    max_rows,
    grow_shift,
    taper,
    r0,
    r1,
    sr0,
    sr1,
    h1,
    s0,
    s1,
    s0n,
    s1n,
    best_s0,
    best_s1,
):  # pragma: no cover - runs compiled
    """The best growth of the shadow by 1, 3 or 5 rows at either end (``_shadow_grow_trials``).

    Its rows' intervals go to ``best_s0``, ``best_s1`` (``s0n``, ``s1n``: scratch).
    Returns ``(has_best, best_e, best_top, best_k)``: whether a trial was valid, its
    energy change, at the top end or not, and its number of rows.
    """
    n_rows = p.shape[0]
    n_cols = p.shape[1] - 1
    has_best = False
    best_e = 0.0
    best_top = False
    best_k = 0
    n_act = sr1 - sr0
    for ki in range(3):
        k = 2 * ki + 1  # 1, 3, 5 rows
        if n_act + k > max_rows:
            break
        for end in range(2):
            top = end == 0
            if (top and sr0 - k < 0) or ((not top) and sr1 + k > n_rows):
                continue
            ref = sr0 if top else sr1 - 1
            step = -1 if top else 1
            for shift in range(-grow_shift, grow_shift + 1):
                for t in range(taper + 1):
                    bad = False
                    for jj in range(k):
                        s0n[jj] = s0[ref] + shift
                        s1n[jj] = s1[ref] + shift - t * (jj + 1)
                        if s0n[jj] < 0 or s1n[jj] > n_cols or s1n[jj] <= s0n[jj]:
                            bad = True
                    if bad:
                        continue
                    for jj in range(k):
                        row = ref + step * (jj + 1)
                        if row >= r0 and row < r1 and s0n[jj] < h1[row]:
                            bad = True
                    if bad:
                        continue  # back into the highlight's rows
                    bs = 0.0
                    bn = 0.0
                    d0 = 0
                    d1 = 0
                    prev0 = s0[ref]
                    prev1 = s1[ref]
                    for jj in range(k):
                        row = ref + step * (jj + 1)
                        bs += _rv(p, row, s0n[jj], s1n[jj])
                        bn += _rv(q, row, s0n[jj], s1n[jj])
                        d0 += abs(s0n[jj] - prev0)
                        d1 += abs(s1n[jj] - prev1)
                        prev0 = s0n[jj]
                        prev1 = s1n[jj]
                    j_t = _j(ts, tn, pressure, sh, nh, ss + bs, ns + bn)
                    e_t = j_t - j_now + smooth * float(d0 + d1)
                    if not has_best or e_t < best_e:
                        has_best = True
                        best_e = e_t
                        best_top = top
                        best_k = k
                        for jj in range(k):
                            best_s0[jj] = s0n[jj]
                            best_s1[jj] = s1n[jj]
    return has_best, best_e, best_top, best_k


@_jit
def _shadow_interval_step(
    p, q, ts, tn, pressure, sh, nh, smooth, r0, r1, sr0, sr1, s0, s1, buf
):  # pragma: no cover - runs compiled
    """Interval moves of the shadow's rows outside the highlight's (``_shadow_interval_step``).

    Each such row's best move of ``s0`` or ``s1`` by -2, -1, 1 or 2, all applied in
    place if together they lower the energy (smoothness included). Returns whether
    they were applied.
    """
    n_cols = p.shape[1] - 1
    shifted = False
    n_own = 0
    for r in range(sr0, sr1):
        if r < r0 or r >= r1:
            n_own += 1
    if n_own:
        ss = _sum_rows(p, sr0, sr1, s0, s1, buf)
        ns = _sum_rows(q, sr0, sr1, s0, s1, buf)
        j_cur = _j(ts, tn, pressure, sh, nh, ss, ns)
        e_now = j_cur + _shadow_smooth(smooth, sr0, sr1, s0, s1)
        own = np.empty(n_own, dtype=np.int64)
        best_d = np.zeros(n_own)
        best_m = np.full(n_own, -1, dtype=np.int64)
        i = 0
        for r in range(sr0, sr1):
            if r < r0 or r >= r1:
                own[i] = r
                i += 1
        for i in range(n_own):
            r = own[i]
            cur_s = _rv(p, r, s0[r], s1[r])
            cur_n = _rv(q, r, s0[r], s1[r])
            for m in range(8):
                d = _shadow_step(m)
                a = s0[r] + (d if m < 4 else 0)
                b = s1[r] + (d if m >= 4 else 0)
                if a >= 0 and a < b and b <= n_cols:
                    j_new = _j(
                        ts,
                        tn,
                        pressure,
                        sh,
                        nh,
                        ss - cur_s + _rv(p, r, a, b),
                        ns - cur_n + _rv(q, r, a, b),
                    )
                    delta = j_new - j_cur
                    if delta < best_d[i] - 1e-9:
                        best_d[i] = delta
                        best_m[i] = m
        any_move = False
        for i in range(n_own):
            if best_m[i] >= 0:
                any_move = True
        if any_move:
            old0 = s0.copy()
            old1 = s1.copy()
            for i in range(n_own):
                m = best_m[i]
                if m >= 0:
                    d = _shadow_step(m)
                    if m < 4:
                        s0[own[i]] += d
                    else:
                        s1[own[i]] += d
            ts2 = _sum_rows(p, sr0, sr1, s0, s1, buf)
            tn2 = _sum_rows(q, sr0, sr1, s0, s1, buf)
            e_t = _j(ts, tn, pressure, sh, nh, ts2, tn2) + _shadow_smooth(smooth, sr0, sr1, s0, s1)
            if e_t < e_now - 1e-9:
                shifted = True
            else:
                s0[:] = old0
                s1[:] = old1
    return shifted


@_jit
def shadow_descend(
    img,
    smooth,
    pressure,
    max_rows,
    grow_shift,
    taper,
    shrink,
    steps_max,
    r0,
    r1,
    sr0,
    sr1,
    h0,
    h1,
    s0,
    s1,
):  # pragma: no cover - runs compiled
    """The loop of :func:`mlo.extract.snakes.shadow_rows`, in place on ``s0``, ``s1``.

    Parameters
    ----------
    img : ndarray of float64, shape (n_rows, n_cols)
        The snippet, NaN = no data.
    smooth, pressure : float
    max_rows, grow_shift, taper : int
    shrink : bool
    steps_max : int
        Most steps.
    r0, r1, sr0, sr1 : int
        The shared rows and the shadow's own (at the start).
    h0, h1, s0, s1 : ndarray of int64, shape (n_rows,)
        The state's intervals (the highlight held fixed); ``s0``, ``s1`` modified in
        place.

    Returns
    -------
    sr0, sr1, iterations : int
    """
    p, q, ts, tn = _cumsums(img)
    n_rows = p.shape[0]
    buf = np.empty(n_rows)
    # The held highlight's sums, over the shared rows (``_Energy.totals``).
    sh = _sum_rows(p, r0, r1, h0, h1, buf)
    nh = _sum_rows(q, r0, r1, h0, h1, buf)
    s0n = np.zeros(5, dtype=np.int64)
    s1n = np.zeros(5, dtype=np.int64)
    best_s0 = np.zeros(5, dtype=np.int64)
    best_s1 = np.zeros(5, dtype=np.int64)
    iterations = 0
    for _ in range(steps_max):
        iterations += 1
        ss = _sum_rows(p, sr0, sr1, s0, s1, buf)
        ns = _sum_rows(q, sr0, sr1, s0, s1, buf)
        j_now = _j(ts, tn, pressure, sh, nh, ss, ns)
        # Growth by 1, 3 or 5 rows at either end (_shadow_grow_trials).
        has_best, best_e, best_top, best_k = _shadow_grow_trials(
            p,
            q,
            ts,
            tn,
            pressure,
            sh,
            nh,
            ss,
            ns,
            j_now,
            smooth,
            max_rows,
            grow_shift,
            taper,
            r0,
            r1,
            sr0,
            sr1,
            h1,
            s0,
            s1,
            s0n,
            s1n,
            best_s0,
            best_s1,
        )
        # Loss of an end row (_shadow_shrink_trials).
        if shrink and sr1 - sr0 > 1:
            for end in range(2):
                top = end == 0
                r_out = sr0 if top else sr1 - 1
                rest0 = sr0 + 1 if top else sr0
                rest1 = sr1 if top else sr1 - 1
                if rest0 >= r1 or rest1 <= r0:
                    continue  # the shadow keeps a row shared with the highlight
                r_in = r_out + (1 if top else -1)
                bs = _rv(p, r_out, s0[r_out], s1[r_out])
                bn = _rv(q, r_out, s0[r_out], s1[r_out])
                j_t = _j(ts, tn, pressure, sh, nh, ss - bs, ns - bn)
                d = abs(s0[r_out] - s0[r_in]) + abs(s1[r_out] - s1[r_in])
                e_t = j_t - j_now + -smooth * float(d)
                if not has_best or e_t < best_e:
                    has_best = True
                    best_e = e_t
                    best_top = top
                    best_k = -1
        moved = False
        if has_best and best_e < -1e-9:
            moved = True
            if best_k < 0:
                if best_top:
                    sr0 += 1
                else:
                    sr1 -= 1
            else:
                ref = sr0 if best_top else sr1 - 1
                step = -1 if best_top else 1
                for jj in range(best_k):
                    row = ref + step * (jj + 1)
                    s0[row] = best_s0[jj]
                    s1[row] = best_s1[jj]
                if best_top:
                    sr0 -= best_k
                else:
                    sr1 += best_k
        # Interval moves of the rows outside the highlight's (_shadow_interval_step).
        shifted = _shadow_interval_step(
            p, q, ts, tn, pressure, sh, nh, smooth, r0, r1, sr0, sr1, s0, s1, buf
        )
        if not (moved or shifted):
            break
    return sr0, sr1, iterations
