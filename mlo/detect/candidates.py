"""Highlight-shadow pairs of mine-like size from an MRF label image (numpy kernels).

A candidate is a group of highlight components and shadow components linked by the
sidescan layout: on the same ping line (row) a shadow pixel lies at most ``gap_m``
further in range (larger column) than a highlight pixel. Linked components are grouped
(connected components of the bipartite highlight-shadow graph), so a highlight or a
shadow broken into pieces by speckle gives one candidate. A group that is too large only
because shadows chain several mine-sized highlights together (a rock field) is split
into one candidate per highlight, with the group's shadow on that highlight's rows; so is
a highlight too large only because a mine touches a rock or two, when it falls into two
or three mine-sized pieces at necks a pixel or two wide (a wreck's highlight falls into
many pieces or stays large, and stays whole).

Given the intensity image, a mine-sized highlight without an MRF shadow is also a
candidate when the seabed just behind it is darker than around it (a faint shadow), or
when it is very bright (far out a mine's shadow can vanish in noise): see
:func:`find_pairs`.

Shadow first: a mine-sized MRF shadow that is in no other candidate (no highlight the
detector accepts in front of it) is a candidate of its own. Glass-fibre casings, far
range and partial burial dim a mine's echo far more than its shadow, and classification
is shadow-based. Its "highlight" is the seabed strip just before the shadow (at most
``gap_m`` nearer the sonar), where the snakes look for a faint echo. Each candidate's
:attr:`Candidate.kind` says which of the three it is.

Sizes are judged in metres from the pixel sizes:

- the highlight and the shadow must share their along-track extent (overlap of their
  row spans at least ``min_overlap`` of the shorter one);
- too small (speckle): along-track extent or shadow length under the minimum -> dropped;
- inside the bounding box of a candidate too large for a mine -> kept, flagged as part
  of it;
- too large for a mine (a wreck, a rock outcrop, a ripple field): along-track extent
  over ``max_along_m``, highlight range extent over ``max_highlight_across_m``, or a
  shadow longer than an object of height ``max_height_m`` can cast from this altitude
  and range (``L = h R / (A - h)``, plus ``shadow_margin_m``) -> kept, with the reason
  in ``Candidate.flag``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from mlo.detect.mrf import HIGHLIGHT, SHADOW

__all__ = ["CANDIDATE_KINDS", "Candidate", "SizeLimits", "find_pairs", "max_shadow_length_m"]

_EIGHT = np.ones((3, 3), dtype=bool)
#: How far beyond a too-large object's outline a candidate is still a piece of it (m):
#: debris and structure around a wreck, within a mine's size of its hull.
_PART_MARGIN_M = 1.0
#: Largest value of a SizeLimits length, metres.
_MAX_LIMIT_M = 50.0


@dataclass(frozen=True)
class SizeLimits:
    """Mine-like size limits, metres.

    Attributes
    ----------
    min_along_m : float
        Least along-track extent of highlight and shadow (default 0.2).
    min_shadow_length_m : float
        Least shadow extent in range (default 0.2).
    min_highlight_area_m2 : float
        Least highlight area (default 0.04).
    max_along_m : float
        Largest along-track extent of a mine's highlight or shadow (default 4.0: a
        3 m cylinder seen broadside, plus speckle).
    max_highlight_across_m : float
        Largest highlight extent in range (default 4.0: like ``max_along_m``, a 3 m
        cylinder, now pointing in range, plus speckle; 3.0 flagged some mine views).
    max_height_m : float
        Tallest mine considered, for the shadow-length limit (default 1.5).
    shadow_margin_m : float
        Slack added to the geometric shadow-length limit (default 1.0).
    gap_m : float
        Largest range gap between a highlight pixel and the shadow behind it (default 1.0).
    min_overlap : float
        Least along-track overlap of highlight and shadow, as a fraction of the shorter
        of the two row spans (default 0.5).
    min_height_m : float
        Least height of the object casting a shadow-only candidate's shadow: that
        shadow must be at least ``h R / (A - h)`` long (default 0.15: a mine half
        buried still stands taller; sand ripples, 5-10 cm, cast shorter shadows). A
        pair's shadow has its echo to vouch for it and needs only
        ``min_shadow_length_m``.
    min_shadow_area_m2 : float
        Least shadow area of a shadow-only candidate (default 0.1: the smallest mine,
        0.3 m across, casts at least 0.3 x 0.3 m even at short range). 50, the largest
        allowed, in effect turns shadow-only candidates off.
    """

    min_along_m: float = 0.2
    min_shadow_length_m: float = 0.2
    min_highlight_area_m2: float = 0.04
    max_along_m: float = 4.0
    max_highlight_across_m: float = 4.0
    max_height_m: float = 1.5
    shadow_margin_m: float = 1.0
    gap_m: float = 1.0
    min_overlap: float = 0.5
    min_height_m: float = 0.15
    min_shadow_area_m2: float = 0.1

    def __post_init__(self) -> None:
        """Every limit a number of metres in [0, 50]; ``min_overlap`` in [0, 1].

        50 m is far beyond any mine (a wreck's size), and keeps the windows that
        these limits size (e.g. a snake's rows, ``max_along_m / pixel``) bounded.

        Raises
        ------
        ValueError
            Naming the first bad field.
        """
        for name, value in self.__dict__.items():
            high = 1.0 if name == "min_overlap" else _MAX_LIMIT_M
            number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
                value, (bool, np.bool_)
            )
            if not (number and 0.0 <= value <= high):
                msg = f"SizeLimits.{name} must be a number in [0, {high:g}], got {value!r}"
                raise ValueError(msg)


#: Values of :attr:`Candidate.kind`.
CANDIDATE_KINDS = ("pair", "highlight_only", "shadow_only")


@dataclass
class Candidate:
    """One candidate object (a highlight-shadow pair, or one of the two) in one side's image.

    Attributes
    ----------
    side : str
    bbox : tuple of 4 ints
        ``(row0, row1, col0, col1)``, half-open, in the side image (rows = pings).
    highlight_mask, shadow_mask : ndarray of bool, shape (row1 - row0, col1 - col0)
        For a ``"highlight_only"`` candidate the shadow mask is the zone just behind
        the highlight; for a ``"shadow_only"`` one the highlight mask is the seabed
        strip just before the shadow (where the snakes start the highlight), not an
        MRF highlight.
    centroid_rc : tuple of float
        Centroid (row, col) of the highlight mask in the side image.
    sizes : dict of str to float
        ``highlight_along_m``, ``highlight_across_m``, ``shadow_along_m``,
        ``shadow_length_m``, ``max_shadow_length_m``, ``highlight_area_m2``,
        ``shadow_area_m2`` (the highlight's 0 for a shadow-only candidate, which also
        has ``min_shadow_length_m`` and ``shadow_height_m``, the height in metres of
        an object casting that shadow).
    flag : str or None
        Why it is not a mine-like candidate although it is a highlight-shadow pair (too
        large for a mine; shadow running into no data), or None.
    kind : {"pair", "highlight_only", "shadow_only"}
        ``"pair"``: an MRF highlight and the MRF shadow behind it (the default);
        ``"highlight_only"``: a mine-sized MRF highlight with a faint shadow or a
        strong echo but no MRF shadow; ``"shadow_only"``: a mine-sized MRF shadow with
        no accepted highlight in front of it.
    """

    side: str
    bbox: tuple[int, int, int, int]
    highlight_mask: np.ndarray
    shadow_mask: np.ndarray
    centroid_rc: tuple[float, float]
    sizes: dict[str, float]
    flag: str | None = None
    kind: str = "pair"

    def __post_init__(self) -> None:
        """Refuse an unknown ``kind``.

        Raises
        ------
        ValueError
            Listing the valid kinds.
        """
        if self.kind not in CANDIDATE_KINDS:
            msg = f"Candidate.kind must be one of {list(CANDIDATE_KINDS)}, got {self.kind!r}"
            raise ValueError(msg)


def max_shadow_length_m(
    ground_range_m: float | np.ndarray,
    altitude_m: float | np.ndarray,
    height_m: float,
) -> np.ndarray:
    """Longest shadow (m, in ground range) an object of ``height_m`` casts at that range.

    Line of sight from a sonar at ``altitude_m``: ``L = h R / (A - h)``; infinite when the
    object is as tall as the sonar is high.

    Parameters
    ----------
    ground_range_m : float or ndarray
        Ground range of the object, metres.
    altitude_m : float or ndarray
        Sonar altitude, metres.
    height_m : float
        Object height, metres.

    Returns
    -------
    ndarray
        Shadow length, metres (broadcast of the inputs).
    """
    r = np.asarray(ground_range_m, dtype=np.float64)
    a = np.asarray(altitude_m, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(a > height_m, height_m * r / (a - height_m), np.inf)
    return out


def _row_span(mask: np.ndarray) -> tuple[int, int]:
    rows = np.flatnonzero(mask.any(axis=1))
    return int(rows[0]), int(rows[-1]) + 1


def find_pairs(
    labels: np.ndarray,
    *,
    side: str,
    pixel_along_m: float,
    pixel_across_m: float,
    ground_range_m: np.ndarray,
    altitude_m: np.ndarray,
    valid: np.ndarray | None = None,
    limits: SizeLimits | None = None,
    image: np.ndarray | None = None,
    weak_shadow_ratio: float = 0.85,
    weak_zone_m: float = 1.0,
    strong_highlight_ratio: float = 3.0,
    split_necks: bool = True,
) -> list[Candidate]:
    """Highlight-shadow pairs in one side's labels.

    Parameters
    ----------
    labels : ndarray of uint8, shape (n_pings, n_cols)
        From :func:`mlo.detect.segment` (0 shadow, 1 background, 2 highlight).
    side : {"port", "starboard"}
    pixel_along_m, pixel_across_m : float
        Pixel size along track (rows) and in range (columns), metres.
    ground_range_m : ndarray, shape (n_cols,)
        Ground range of each column, metres.
    altitude_m : ndarray, shape (n_pings,)
        Sonar altitude per ping, metres.
    valid : ndarray of bool, shape (n_pings, n_cols), optional
        Where the image has data. A shadow that touches no data or the image's first or
        last column is open (its length unknown): the candidate is flagged.
    limits : SizeLimits, optional
        Defaults to ``SizeLimits()``.
    image : ndarray, shape (n_pings, n_cols), optional
        The intensity the labels came from. When given, a mine-sized highlight with no
        MRF shadow behind it is still a candidate if the zone of ``weak_zone_m`` just
        behind it on its rows is darker, by the ratio ``weak_shadow_ratio`` or more,
        than the seabed on the same rows 1-3 m before and beyond (a faint shadow, as at
        long range, where beam spreading and noise fill it in; the snakes then outline
        it by region statistics). Its ``sizes["weak_shadow_ratio"]`` holds the ratio.
        So is a mine-sized highlight whose mean is at least ``strong_highlight_ratio``
        times that seabed's, if the zone behind it is not clearly brighter than the
        seabed (ratio under 1.5): far out, the shadow of a mine can vanish in the noise
        while its highlight stays.
    weak_shadow_ratio, weak_zone_m, strong_highlight_ratio : float
        Defaults 0.85, 1.0 m and 3.0.
    split_necks : bool
        Cut a highlight too large only because a mine touches a rock or two at its
        necks, when that gives two or three mine-sized pieces (default True: it finds
        more mines on rocky seabed for a few per cent more false alarms).

    Returns
    -------
    list of Candidate
        Sorted by (row, col) of the highlight centroid. Cost O(pixels) plus
        O(components log components). Besides the pairs (``kind="pair"``) and the
        highlights above (``"highlight_only"``), every MRF shadow in none of those,
        mine-sized and cast by an object between ``limits.min_height_m`` and
        ``limits.max_height_m`` tall (:func:`_shadow_only`), is a ``"shadow_only"``
        candidate, whether or not ``image`` is given.
    """
    lim = SizeLimits() if limits is None else limits
    lab_h, n_h = ndimage.label(labels == HIGHLIGHT, structure=_EIGHT)
    lab_s, n_s = ndimage.label(labels == SHADOW, structure=_EIGHT)
    n_cols = labels.shape[1]
    gap_px = max(1, round(lim.gap_m / pixel_across_m))
    # Links: a highlight pixel and a shadow pixel up to gap_px further on its row.
    hr, hc = np.nonzero(lab_h)
    hid = lab_h[hr, hc]
    links_h, links_s = [], []
    for d in range(1, gap_px + 1):
        c = hc + d
        ok = c < n_cols
        sid = lab_s[hr[ok], c[ok]]
        hit = sid > 0
        links_h.append(hid[ok][hit])
        links_s.append(sid[hit])
    lh = np.concatenate(links_h)
    ls = np.concatenate(links_s)
    out: list[Candidate] = []
    if lh.size:
        out.extend(
            _linked(
                labels,
                lab_h,
                lab_s,
                n_h,
                n_s,
                lh,
                ls,
                side=side,
                pixel_along_m=pixel_along_m,
                pixel_across_m=pixel_across_m,
                ground_range_m=ground_range_m,
                altitude_m=altitude_m,
                valid=valid,
                lim=lim,
                split_necks=split_necks,
            )
        )
    if image is not None and n_h:
        # Highlights already in a candidate are done; one linked only to a speck of
        # MRF shadow too small for a pair may still have a faint shadow behind it.
        linked = np.zeros(n_h + 1, dtype=bool)
        for cand in out:
            r0, _, c0, _ = cand.bbox
            rr, cc = np.nonzero(cand.highlight_mask)
            linked[np.unique(lab_h[rr + r0, cc + c0])] = True
        out.extend(
            _weak(
                labels,
                lab_h,
                linked,
                image,
                side=side,
                pixel_along_m=pixel_along_m,
                pixel_across_m=pixel_across_m,
                ground_range_m=ground_range_m,
                altitude_m=altitude_m,
                lim=lim,
                ratio=weak_shadow_ratio,
                zone_m=weak_zone_m,
                strong=strong_highlight_ratio,
            )
        )
    if n_s:
        out.extend(
            _shadow_only(
                lab_s,
                out,
                side=side,
                pixel_along_m=pixel_along_m,
                pixel_across_m=pixel_across_m,
                ground_range_m=ground_range_m,
                altitude_m=altitude_m,
                valid=valid,
                lim=lim,
            )
        )
    _flag_parts(out, margin_px=(_PART_MARGIN_M / pixel_along_m, _PART_MARGIN_M / pixel_across_m))
    out.sort(key=lambda c: c.centroid_rc)
    return out


def _linked(
    labels,
    lab_h,
    lab_s,
    n_h,
    n_s,
    lh,
    ls,
    *,
    side,
    pixel_along_m,
    pixel_across_m,
    ground_range_m,
    altitude_m,
    valid,
    lim,
    split_necks=True,
) -> list[Candidate]:
    """Candidates from MRF highlight and shadow components linked along range."""
    n_cols = labels.shape[1]
    # Bipartite graph: nodes 0..n_h-1 highlight comps, n_h..n_h+n_s-1 shadow comps.
    n_nodes = n_h + n_s
    graph = coo_matrix((np.ones(lh.size), (lh - 1, n_h + ls - 1)), shape=(n_nodes, n_nodes))
    _, group = connected_components(graph, directed=False)
    linked_h = np.zeros(n_h, dtype=bool)
    linked_h[lh - 1] = True
    linked_s = np.zeros(n_s, dtype=bool)
    linked_s[ls - 1] = True
    group_h = np.where(linked_h, group[:n_h], -1)
    group_s = np.where(linked_s, group[n_h:], -1)
    # Map each pixel to its group (-1 = unlinked) and take the bounding boxes.
    pix_group = np.full(labels.shape, -1, dtype=np.int64)
    pix_group[lab_h > 0] = group_h[lab_h[lab_h > 0] - 1]
    pix_group[lab_s > 0] = group_s[lab_s[lab_s > 0] - 1]
    groups = np.unique(pix_group[pix_group >= 0])
    remap = np.zeros(int(groups.max()) + 2, dtype=np.int64)
    remap[groups + 1] = np.arange(1, groups.size + 1)
    glab = remap[pix_group + 1]
    slices = ndimage.find_objects(glab)
    px_area = pixel_along_m * pixel_across_m
    out: list[Candidate] = []

    def make(hm: np.ndarray, sm: np.ndarray, sl: tuple[slice, slice]) -> Candidate | None:
        if not hm.any() or not sm.any():
            return None
        h0, h1 = _row_span(hm)
        s0, s1 = _row_span(sm)
        overlap = min(h1, s1) - max(h0, s0)
        if overlap < lim.min_overlap * min(h1 - h0, s1 - s0):
            return None
        row_len_s = sm.sum(axis=1)
        hcols = np.flatnonzero(hm.any(axis=0))
        sizes = {
            "highlight_along_m": (h1 - h0) * pixel_along_m,
            "highlight_across_m": float(hcols[-1] - hcols[0] + 1) * pixel_across_m,
            "shadow_along_m": (s1 - s0) * pixel_along_m,
            "shadow_length_m": float(row_len_s.max()) * pixel_across_m,
            "highlight_area_m2": float(hm.sum()) * px_area,
            "shadow_area_m2": float(sm.sum()) * px_area,
        }
        if (
            min(sizes["highlight_along_m"], sizes["shadow_along_m"]) < lim.min_along_m
            or sizes["shadow_length_m"] < lim.min_shadow_length_m
            or sizes["highlight_area_m2"] < lim.min_highlight_area_m2
        ):
            return None
        touches = _touches_no_data(sm, sl, valid, labels.shape)
        rr, cc = np.nonzero(hm)
        cen = (float(rr.mean()) + sl[0].start, float(cc.mean()) + sl[1].start)
        far_col = min(sl[1].start + int(hcols[-1]), n_cols - 1)
        alt = float(np.median(altitude_m[sl[0]]))
        lmax = float(max_shadow_length_m(ground_range_m[far_col], alt, lim.max_height_m))
        sizes["max_shadow_length_m"] = lmax + lim.shadow_margin_m
        return Candidate(
            side=side,
            bbox=(sl[0].start, sl[0].stop, sl[1].start, sl[1].stop),
            highlight_mask=hm,
            shadow_mask=sm,
            centroid_rc=cen,
            sizes=sizes,
            flag=_flag(sizes, lim, touches),
        )

    margin = max(1, round(0.3 / pixel_along_m))
    for g, sl in enumerate(slices, start=1):
        if sl is None:
            continue
        inside = glab[sl] == g
        hm = inside & (labels[sl] == HIGHLIGHT)
        sm = inside & (labels[sl] == SHADOW)
        cand = make(hm, sm, sl)
        if cand is None:
            continue
        comps = np.unique(lab_h[sl][hm])
        if not (cand.flag and cand.flag.startswith("too large")):
            out.append(cand)
            continue
        # A group too large only because its shadows chain several mine-sized
        # highlights together (rock and gravel fields) is split: each highlight with the
        # group's shadow on its own rows, behind it. A highlight too large on its own is
        # cut at its necks when that gives two or three mine-sized pieces (a mine
        # touching rocks: on rocky legs of survey seeds 10-15, 2 of 72 mine views were
        # lost so, and are found with this); otherwise (a wreck) the group stays whole.
        pieces = []
        rows = np.arange(hm.shape[0])[:, None]
        cols = np.arange(hm.shape[1])[None, :]
        parts = []
        for k in comps:
            hk = lab_h[sl] == k
            split = [hk] if _mine_sized(hk, pixel_along_m, pixel_across_m, lim) else None
            if split is None and split_necks:
                # A highlight too large on its own may be a mine touching a rock: cut
                # at necks a pixel or two wide, if every piece is then mine-sized.
                split = _split_at_necks(hk, pixel_along_m, pixel_across_m, lim)
            if split is None:
                parts = []
                break
            parts.extend(split)
        if len(parts) < 2:
            out.append(cand)
            continue
        for hk in parts:
            r_a, r_b = _row_span(hk)
            kc = np.flatnonzero(hk.any(axis=0))
            sk = sm & (rows >= r_a - margin) & (rows < r_b + margin) & (cols > kc[0])
            piece = make(hk, sk, sl)
            if piece is not None:
                piece.sizes["split_from_group"] = 1.0
                pieces.append(piece)
        out.extend(pieces if pieces else [cand])
    return out


def _extent_m(hk: np.ndarray, pixel_along_m: float, pixel_across_m: float) -> tuple[float, float]:
    """Along-track and range extents (m) of a highlight mask."""
    r_a, r_b = _row_span(hk)
    kc = np.flatnonzero(hk.any(axis=0))
    return (r_b - r_a) * pixel_along_m, float(kc[-1] - kc[0] + 1) * pixel_across_m


def _mine_sized(
    hk: np.ndarray, pixel_along_m: float, pixel_across_m: float, lim, scale: float = 1.0
) -> bool:
    """Whether a highlight's extents are within ``scale`` times the mine limits."""
    along, across = _extent_m(hk, pixel_along_m, pixel_across_m)
    return along <= scale * lim.max_along_m and across <= scale * lim.max_highlight_across_m


def _split_at_necks(
    hk: np.ndarray,
    pixel_along_m: float,
    pixel_across_m: float,
    lim,
    max_erosion: int = 2,
    max_pieces: int = 3,
) -> list[np.ndarray] | None:
    """A highlight cut where it narrows to a neck, or None when that gives no mine pieces.

    The highlight is eroded one pixel at a time (up to ``max_erosion``) until its core
    falls apart; the cores grow back inside the highlight
    (:func:`skimage.segmentation.expand_labels`: each pixel joins the nearest core).
    Accepted only for a highlight at most twice the mine limits in extent, with two to
    ``max_pieces`` pieces, every one mine-sized: a mine touching a rock or two, not a
    wreck, whose highlight is longer, falls into many pieces (each of the Scotsman
    wreck's two 15 m highlights: 4) or stays large. Pieces smaller than the minimum
    area are dropped with their neck.
    """
    from skimage.segmentation import expand_labels

    if not _mine_sized(hk, pixel_along_m, pixel_across_m, lim, scale=2.0):
        return None  # more than two mines' length: a wreck or an outcrop, not a mine by a rock
    core = hk
    for n_eroded in range(1, max_erosion + 1):
        core = ndimage.binary_erosion(core, structure=_EIGHT)
        lab, n = ndimage.label(core, structure=_EIGHT)
        if n >= 2:
            grown = expand_labels(lab, distance=n_eroded + 1) * hk
            area = pixel_along_m * pixel_across_m
            counts = np.bincount(grown.ravel(), minlength=n + 1)
            pieces = [
                grown == k for k in range(1, n + 1) if counts[k] * area >= lim.min_highlight_area_m2
            ]
            if not 2 <= len(pieces) <= max_pieces:
                return None
            if all(_mine_sized(p, pixel_along_m, pixel_across_m, lim) for p in pieces):
                return pieces
        if n == 0:
            return None
    return None


def _weak(
    labels,
    lab_h,
    linked,
    image,
    *,
    side,
    pixel_along_m,
    pixel_across_m,
    ground_range_m,
    altitude_m,
    lim,
    ratio,
    zone_m,
    strong,
) -> list[Candidate]:
    """Candidates from mine-sized unlinked highlights with a faint shadow behind them."""
    n_rows, n_cols = labels.shape
    x = np.where(np.isfinite(image), image, 0.0).astype(np.float64)
    ok = np.isfinite(image)
    cs_x = np.zeros((n_rows, n_cols + 1))
    cs_n = np.zeros((n_rows, n_cols + 1))
    np.cumsum(x, axis=1, out=cs_x[:, 1:])
    np.cumsum(ok, axis=1, out=cs_n[:, 1:])
    zone = max(2, round(zone_m / pixel_across_m))
    ref0 = round(1.0 / pixel_across_m)
    ref1 = round(3.0 / pixel_across_m)
    px_area = pixel_along_m * pixel_across_m
    out: list[Candidate] = []
    for k, sl in enumerate(ndimage.find_objects(lab_h), start=1):
        if sl is None or linked[k]:
            continue
        hm = lab_h[sl] == k
        h_rows = sl[0].stop - sl[0].start
        area = float(hm.sum()) * px_area
        along = h_rows * pixel_along_m
        across = (sl[1].stop - sl[1].start) * pixel_across_m
        if (
            along < max(lim.min_along_m, 0.3)
            or area < 2 * lim.min_highlight_area_m2
            or along > lim.max_along_m
            or across > lim.max_highlight_across_m
        ):
            continue
        rows = np.arange(sl[0].start, sl[0].stop)
        has = hm.any(axis=1)
        rows = rows[has]
        cols = np.arange(sl[1].start, sl[1].stop)
        far = np.where(hm[has], cols[None, :] + 1, 0).max(axis=1)
        near = np.where(hm[has], cols[None, :], n_cols).min(axis=1)

        def total(a, b, rows=rows):
            a = np.clip(a, 0, n_cols)
            b = np.clip(b, 0, n_cols)
            return (cs_x[rows, b] - cs_x[rows, a]).sum(), (cs_n[rows, b] - cs_n[rows, a]).sum()

        zs, zn = total(far, far + zone)
        rs1, rn1 = total(far + zone + ref0, far + zone + ref1)
        rs2, rn2 = total(near - ref1, near - ref0)
        if zn < 0.8 * zone * rows.size or rn1 + rn2 < zone * rows.size:
            continue
        ref = (rs1 + rs2) / (rn1 + rn2)
        r = (zs / zn) / ref
        hl_ratio = float(image[sl][hm].mean()) / ref if ref > 0 else 0.0
        # A strong highlight needs only that the seabed behind it be not clearly
        # brighter than around (the MRF's highlight is conservative: the object's bright
        # tail can lie in the zone).
        if not (r < ratio or (hl_ratio >= strong and r < 1.5)):
            continue
        r0, r1 = int(rows[0]), int(rows[-1]) + 1
        c0, c1 = sl[1].start, min(int(far.max()) + zone, n_cols)
        hmask = lab_h[r0:r1, c0:c1] == k
        smask = np.zeros_like(hmask)
        cc = np.arange(c0, c1)[None, :]
        smask[rows - r0] = (cc >= far[:, None]) & (cc < far[:, None] + zone)
        smask &= ~hmask
        rr, cc2 = np.nonzero(hmask)
        far_col = min(int(far.max()), n_cols - 1)
        alt = float(np.median(altitude_m[r0:r1]))
        lmax = float(max_shadow_length_m(ground_range_m[far_col], alt, lim.max_height_m))
        sizes = {
            "highlight_along_m": along,
            "highlight_across_m": across,
            "shadow_along_m": along,
            "shadow_length_m": zone * pixel_across_m,
            "highlight_area_m2": area,
            "shadow_area_m2": float(smask.sum()) * px_area,
            "max_shadow_length_m": lmax + lim.shadow_margin_m,
            "weak_shadow_ratio": float(r),
            "highlight_ratio": hl_ratio,
        }
        out.append(
            Candidate(
                side=side,
                bbox=(r0, r1, c0, c1),
                highlight_mask=hmask,
                shadow_mask=smask,
                centroid_rc=(float(rr.mean()) + r0, float(cc2.mean()) + c0),
                sizes=sizes,
                flag=None,
                kind="highlight_only",
            )
        )
    return out


def _shadow_only(
    lab_s: np.ndarray,
    found: list[Candidate],
    *,
    side: str,
    pixel_along_m: float,
    pixel_across_m: float,
    ground_range_m: np.ndarray,
    altitude_m: np.ndarray,
    valid: np.ndarray | None,
    lim: SizeLimits,
) -> list[Candidate]:
    """Candidates from mine-sized MRF shadows that are in no candidate of ``found``.

    A shadow component is kept when its along-track extent is in
    ``[min_along_m, max_along_m]``, its area at least ``min_shadow_area_m2``, and its
    longest row between the shadows of objects ``min_height_m`` and ``max_height_m``
    tall at its near edge's range (``L = h R / (A - h)``; the longer with
    ``shadow_margin_m``, and at least ``min_shadow_length_m``), when it has seabed
    before it and does not run into no data (its length would be unknown). Too
    large a shadow with no echo is not a candidate at all (a rock's or a sand
    wave's). Its highlight mask is the strip of ``gap_m`` just before it on each of
    its rows, where the snakes start the highlight. Cost O(pixels) for the
    component sizes plus O(box pixels) per component passing them.
    """
    px_area = pixel_along_m * pixel_across_m
    covered = np.zeros(lab_s.shape, dtype=bool)
    for cand in found:
        r0, r1, c0, c1 = cand.bbox
        covered[r0:r1, c0:c1] |= cand.shadow_mask
    taken = np.zeros(int(lab_s.max()) + 1, dtype=bool)
    taken[np.unique(lab_s[covered])] = True
    area = np.bincount(lab_s.ravel(), minlength=taken.size) * px_area
    gap_px = max(1, round(lim.gap_m / pixel_across_m))
    out: list[Candidate] = []
    for k, sl in enumerate(ndimage.find_objects(lab_s), start=1):
        along = (sl[0].stop - sl[0].start) * pixel_along_m if sl is not None else 0.0
        if (
            sl is None
            or taken[k]
            or area[k] < lim.min_shadow_area_m2
            or not lim.min_along_m <= along <= lim.max_along_m
            or sl[1].start < gap_px
        ):
            continue
        sm = lab_s[sl] == k
        rows = np.flatnonzero(sm.any(axis=1))
        near = sl[1].start + np.argmax(sm[rows], axis=1)
        length = float(sm.sum(axis=1).max()) * pixel_across_m
        r_near = float(ground_range_m[int(np.median(near))])
        alt = float(np.median(altitude_m[sl[0]]))
        lmin = float(max_shadow_length_m(r_near, alt, lim.min_height_m))
        lmax = float(max_shadow_length_m(r_near, alt, lim.max_height_m)) + lim.shadow_margin_m
        if not max(lim.min_shadow_length_m, lmin) <= length <= lmax:
            continue
        if _touches_no_data(sm, sl, valid, lab_s.shape):
            continue
        r0, r1 = sl[0].start, sl[0].stop
        c0 = int(near.min()) - gap_px
        c1 = sl[1].stop
        cols = np.arange(c0, c1)[None, :]
        strip = np.zeros((r1 - r0, c1 - c0), dtype=bool)
        strip[rows] = (cols >= near[:, None] - gap_px) & (cols < near[:, None])
        smask = np.zeros_like(strip)
        smask[:, sl[1].start - c0 :] = sm
        strip &= ~smask
        if valid is not None and valid[r0:r1, c0:c1][strip].mean() < 0.8:
            continue  # no seabed before the shadow (nadir gap, missing pings)
        rr, cc = np.nonzero(strip)
        sizes = {
            "highlight_along_m": 0.0,
            "highlight_across_m": 0.0,
            "shadow_along_m": along,
            "shadow_length_m": length,
            "highlight_area_m2": 0.0,
            "shadow_area_m2": float(area[k]),
            "max_shadow_length_m": lmax,
            "min_shadow_length_m": max(lim.min_shadow_length_m, lmin),
            "shadow_height_m": alt * length / max(r_near + length, 1e-6),
        }
        out.append(
            Candidate(
                side=side,
                bbox=(r0, r1, c0, c1),
                highlight_mask=strip,
                shadow_mask=smask,
                centroid_rc=(float(rr.mean()) + r0, float(cc.mean()) + c0),
                sizes=sizes,
                kind="shadow_only",
            )
        )
    return out


def _flag_parts(cands: list[Candidate], *, margin_px: tuple[float, float] = (0.0, 0.0)) -> None:
    """Flag candidates whose highlight centroid lies on a too-large candidate's outline.

    A pair inside a wreck's outline is a piece of the wreck (debris, structure), not a
    separate object. The outline is the large candidate's highlight and shadow masks
    with their holes filled (a wreck's hull encloses dark and bright parts alike) and
    grown by ``margin_px`` (rows, columns), not its bounding box: a sprawling rock
    outcrop's box covers tens of metres of open seabed around it, and an object on that
    seabed is not a piece of the rock. Cost O(n_candidates x n_large) lookups after one
    hole filling and one maximum filter per large candidate.
    """
    large = [
        c
        for c in cands
        if c.flag and c.flag.startswith("too large") and "split_from_group" not in c.sizes
    ]
    outlines = [_outline(big, margin_px) for big in large]
    for c in cands:
        if c.flag:
            continue
        r, col = c.centroid_rc
        for big, (outline, top, left) in zip(large, outlines, strict=True):
            i, j = int(r) - top, int(col) - left
            if 0 <= i < outline.shape[0] and 0 <= j < outline.shape[1] and outline[i, j]:
                r0, r1, c0, c1 = big.bbox
                c.flag = f"part of a larger object (rows {r0}-{r1}, columns {c0}-{c1})"
                break


def _outline(cand: Candidate, margin_px: tuple[float, float]) -> tuple[np.ndarray, int, int]:
    """A candidate's filled highlight-and-shadow outline grown by ``margin_px`` pixels.

    Returns the mask and the side-image row and column of its first pixel (the box
    grown by the margin).
    """
    r0, r1, c0, c1 = cand.bbox
    half_r, half_c = (max(round(m), 0) for m in margin_px)
    mask = np.zeros((r1 - r0 + 2 * half_r, c1 - c0 + 2 * half_c), dtype=bool)
    inner = mask[half_r : half_r + r1 - r0, half_c : half_c + c1 - c0]
    for part in (cand.highlight_mask, cand.shadow_mask):
        if part is not None and part.shape == inner.shape:
            inner |= part
    mask = ndimage.binary_fill_holes(mask)
    if half_r or half_c:
        # a rectangle of the margin in metres: the pixels are not square
        mask = ndimage.maximum_filter(mask, size=(2 * half_r + 1, 2 * half_c + 1))
    return mask, r0 - half_r, c0 - half_c


def _touches_no_data(
    sm: np.ndarray, sl: tuple[slice, slice], valid: np.ndarray | None, shape: tuple[int, int]
) -> bool:
    if sl[1].start == 0 and sm[:, 0].any():
        return True
    if sl[1].stop == shape[1] and sm[:, -1].any():
        return True
    if valid is None:
        return False
    r0, r1 = max(sl[0].start - 1, 0), min(sl[0].stop + 1, shape[0])
    c0, c1 = max(sl[1].start - 1, 0), min(sl[1].stop + 1, shape[1])
    big = np.zeros((r1 - r0, c1 - c0), dtype=bool)
    big[sl[0].start - r0 : sl[0].stop - r0, sl[1].start - c0 : sl[1].stop - c0] = sm
    grown = ndimage.binary_dilation(big, structure=_EIGHT)
    return bool(np.any(grown & ~valid[r0:r1, c0:c1]))


def _flag(sizes: dict[str, float], limits: SizeLimits, touches: bool) -> str | None:
    reasons = []
    big = oversize_reason(sizes, limits)
    if big:
        reasons.append(big)
    if touches:
        reasons.append("shadow runs into no data (open shadow)")
    return "; ".join(reasons) or None


def oversize_reason(sizes: dict[str, float], limits: SizeLimits) -> str | None:
    """Why measured sizes (keys as in :attr:`Candidate.sizes`) exceed a mine's, or None."""
    reasons = []
    for key in ("highlight_along_m", "shadow_along_m"):
        if sizes[key] > limits.max_along_m:
            reasons.append(f"{key[:-2]} {sizes[key]:.1f} m > {limits.max_along_m:.1f} m")
    if sizes["highlight_across_m"] > limits.max_highlight_across_m:
        reasons.append(
            f"highlight_across {sizes['highlight_across_m']:.1f} m > "
            f"{limits.max_highlight_across_m:.1f} m"
        )
    if sizes["shadow_length_m"] > sizes["max_shadow_length_m"]:
        reasons.append(
            f"shadow_length {sizes['shadow_length_m']:.1f} m > "
            f"{sizes['max_shadow_length_m']:.1f} m (a {limits.max_height_m:.1f} m tall object)"
        )
    if not reasons:
        return None
    return "too large for a mine: " + "; ".join(reasons)
