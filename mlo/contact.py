"""The Contact: one detection in one leg, from detection through classification.

Snippet frame
-------------
Every array of a contact (``snippet``, ``highlight_mask``, ``shadow_mask``) has
shape ``(n_rows, n_cols)``: rows are pings (along track, increasing in the
direction of travel), columns are ground range increasing *away from the sonar*,
on both sides. Column ``j`` lies at ground range ``range0_m + j * pixel_across_m``
and row ``i`` at along-track distance ``i * pixel_along_m`` from the snippet's
first row. Contours are ``(n_points, 2)`` arrays of ``(row, col)`` in pixels.

Orientation
-----------
``orientation_deg`` of a fitted cylinder is the angle of its axis from the
along-track (row) axis towards the away-from-sonar (column) axis, in the snippet
frame, in [0, 180). The snippet frame is right-handed on starboard and mirrored
on port; :func:`orientation_to_bearing` converts to a true bearing.
"""

from __future__ import annotations

import types
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from mlo.classify import InitialEstimates

__all__ = [
    "CLASSES",
    "FACTORS",
    "SKIP_REASONS",
    "ClassFit",
    "Contact",
    "ContactGeometry",
    "axis_difference_deg",
    "bearing_to_orientation",
    "orientation_to_bearing",
]

#: The mine classes of the mass function's frame (the frame adds "clutter"); the
#: classifier's shape models (:data:`mlo.shapes.SHAPES`) map their fits onto them.
CLASSES: tuple[str, str, str] = ("cylinder", "sphere", "cone")

#: Membership factors of a :class:`ClassFit` (``omega_<name>``), in the order the
#: outputs write them; ``omega_final`` is their product.
FACTORS: tuple[str, ...] = ("haus", "par", "high")

#: Why a class search was skipped: :attr:`ClassFit.skip_code` -> short label (the
#: human-readable :attr:`ClassFit.skipped` message starts with it).
SKIP_REASONS: Mapping[str, str] = types.MappingProxyType(
    {
        "empty_shadow": "empty shadow",
        "cheap_factors_zero": "cheap factors zero",
        "mines_decided_clutter": "not needed: the mine shapes decided clutter",
    }
)


@dataclass(frozen=True)
class ContactGeometry:
    """What the shadow simulator needs to know about how a contact was seen.

    Attributes
    ----------
    altitude_m : float
        Sonar height above the seabed at the contact's ping.
    range0_m : float
        Ground range of column 0 of the snippet (pixel centre), metres.
    pixel_along_m, pixel_across_m : float
        Pixel size along track (rows) and across track (columns), metres.
    heading_deg : float
        Vehicle heading (degrees true) at the contact's ping.
    side : str
        ``"port"`` or ``"starboard"``.
    """

    altitude_m: float
    range0_m: float
    pixel_along_m: float
    pixel_across_m: float
    heading_deg: float
    side: str

    def ground_range(self, n_cols: int) -> np.ndarray:
        """Ground range (m) of each snippet column."""
        return self.range0_m + self.pixel_across_m * np.arange(n_cols, dtype=np.float64)


@dataclass(init=False)
class ClassFit:
    """The best fit of one shape class to a contact's shadow.

    Construct it with the factors as data (``factors={"haus": ..., "par": ...,
    "high": ...}``) or, as before, with ``omega_haus, omega_par, omega_high`` (and
    ``omega_final``) positionally or by keyword.

    Attributes
    ----------
    hausdorff_m : float
        Best Hausdorff distance found, metres (inf when the class was skipped).
    params : dict of str to float
        Best parameters (``radius_m``, ``length_m``, ``orientation_deg``, ``burial_m``,
        ``top_radius_m``, ``height_m`` as apply to the class).
    factors : dict of str to float
        Membership factors by name (:data:`FACTORS` for the classifier's fits); each is
        also readable as ``omega_<name>`` (NaN when the fit has no such factor).
    omega_final : float
        The final membership: the product of the factors unless given.
    n_evaluated : int
        Synthetic shadows simulated for this class.
    skipped : str or None
        Why the search was skipped, human-readable (e.g. ``"cheap factors zero
        (omega_high=0, ...)"``), or None.
    skip_code : str or None
        The same as a short code, a key of :data:`SKIP_REASONS`, or None.
    """

    hausdorff_m: float
    params: dict[str, float]
    factors: dict[str, float]
    omega_final: float
    n_evaluated: int = 0
    skipped: str | None = None
    skip_code: str | None = None

    def __init__(
        self,
        hausdorff_m: float,
        params: dict[str, float],
        omega_haus: float | None = None,
        omega_par: float | None = None,
        omega_high: float | None = None,
        omega_final: float | None = None,
        n_evaluated: int = 0,
        skipped: str | None = None,
        *,
        factors: Mapping[str, float] | None = None,
        skip_code: str | None = None,
    ) -> None:
        legacy = {"haus": omega_haus, "par": omega_par, "high": omega_high}
        if factors is None:
            factors = {k: v for k, v in legacy.items() if v is not None}
        elif any(v is not None for v in legacy.values()):
            msg = "ClassFit: give the factors either as factors= or as omega_*, not both"
            raise TypeError(msg)
        if omega_final is None:
            omega_final = 1.0
            for value in factors.values():
                omega_final = omega_final * value
        self.hausdorff_m = hausdorff_m
        self.params = params
        self.factors = dict(factors)
        self.omega_final = omega_final
        self.n_evaluated = n_evaluated
        self.skipped = skipped
        self.skip_code = skip_code

    @property
    def omega_haus(self) -> float:
        """The Hausdorff-fit factor ``factors["haus"]`` (NaN without it)."""
        return self.factors.get("haus", float("nan"))

    @property
    def omega_par(self) -> float:
        """The size-plausibility factor ``factors["par"]`` (NaN without it)."""
        return self.factors.get("par", float("nan"))

    @property
    def omega_high(self) -> float:
        """The highlight-elongation factor ``factors["high"]`` (NaN without it)."""
        return self.factors.get("high", float("nan"))


@dataclass
class Contact:
    """One detection in one leg (DESIGN.md section 3).

    Attributes
    ----------
    contact_id : str
        Unique within a run, e.g. ``"<leg_id>-s0012"``.
    leg_id : str
    side : str
    ping : float
        Ping index (in the leg) of the highlight centroid.
    ground_range_m : float
        Ground range of the highlight centroid.
    geometry : ContactGeometry
    snippet : ndarray, shape (n_rows, n_cols), float32
        Normalised ground-range intensity around the contact.
    highlight_mask, shadow_mask : ndarray of bool, shape (n_rows, n_cols)
    highlight_contour, shadow_contour : ndarray, shape (n_points, 2)
        Closed perimeters in (row, col) pixels.
    row0 : int
        Ping index of snippet row 0 in the leg.
    object_ground_range_m : float
        Ground range of the object's estimated centre: the boundary between the
        highlight and the shadow behind it (an object on the seabed hides the ground
        just behind its centre, so its shadow starts there, while its highlight, the
        near face shifted nearer still by layover, lies a few tenths of a metre
        closer to the sonar). NaN when the contact has no such boundary; see
        :attr:`position_ground_range_m`.
    lat, lon : float
        WGS84 position of the object: ping ``ping``, ground range
        :attr:`position_ground_range_m` (NaN until georeferenced).
    false_alarm : str or None
        Why extraction flagged it as a false alarm (kept for review), or None.
    fits : dict of str to ClassFit
        Per shape model of the classifier (:data:`mlo.shapes.SHAPES`: the classes of
        :data:`CLASSES`), after classification.
    mass : ndarray, shape (16,) or None
        Mass function over bitmask subsets of the frame (see :mod:`mlo.evidence`).
    info : dict
        Anything else a stage wants to record (detection scores, elongation, ...).
    provenance : list of dict
        One record per stage that touched the contact.
    estimates : InitialEstimates or None
        The moment- and shadow-based first guesses the classifier started from
        (:func:`mlo.classify.initial_estimates`: ``height_m``, ``elongation``, ...);
        None before classification or with an empty shadow.
    mine_log_lr : float
        Extraction's mine-against-seabed evidence (:func:`mlo.extract.contacts.mine_log_lr`),
        NaN when extraction did not judge the contact.
    time : numpy.datetime64
        UTC time of the contact's ping, interpolated at :attr:`ping` along the leg
        (``datetime64[ns]``, NaT until georeferenced or when the leg has no times).
    file_ping : float
        The file's own ping index (the leg's ``file_ping`` coordinate: index among the
        file's sonar pings, as OpenSidescan and SonarWiz count) interpolated at
        :attr:`ping`; NaN until georeferenced or when the leg has no such coordinate.
    seabed : str
        The seabed class of the tile the contact lies in (:mod:`mlo.seabed`), or ``""``
        when the leg was not characterised.
    seabed_complexity : float
        That tile's seabed complexity in [0, 1] (0 plain, 1 the most complex seabed:
        rock, boulders), NaN when not characterised.
    """

    contact_id: str
    leg_id: str
    side: str
    ping: float
    ground_range_m: float
    geometry: ContactGeometry
    snippet: np.ndarray
    highlight_mask: np.ndarray
    shadow_mask: np.ndarray
    highlight_contour: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    shadow_contour: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    row0: int = 0
    object_ground_range_m: float = float("nan")
    lat: float = float("nan")
    lon: float = float("nan")
    false_alarm: str | None = None
    fits: dict[str, ClassFit] = field(default_factory=dict)
    mass: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)
    provenance: list[dict[str, Any]] = field(default_factory=list)
    estimates: InitialEstimates | None = None
    mine_log_lr: float = float("nan")
    time: np.datetime64 = field(default_factory=lambda: np.datetime64("NaT", "ns"))
    file_ping: float = float("nan")
    seabed: str = ""
    seabed_complexity: float = float("nan")

    @property
    def position_ground_range_m(self) -> float:
        """Ground range of the object: :attr:`object_ground_range_m`, else the highlight's."""
        if np.isfinite(self.object_ground_range_m):
            return float(self.object_ground_range_m)
        return float(self.ground_range_m)

    def __post_init__(self) -> None:
        shape = np.shape(self.snippet)
        if len(shape) != 2:
            msg = f"contact {self.contact_id}: snippet must be 2-D, got shape {shape}"
            raise ValueError(msg)
        for name in ("highlight_mask", "shadow_mask"):
            if np.shape(getattr(self, name)) != shape:
                msg = (
                    f"contact {self.contact_id}: {name} has shape "
                    f"{np.shape(getattr(self, name))}, snippet has {shape}"
                )
                raise ValueError(msg)
        if self.side not in ("port", "starboard"):
            msg = (
                f"contact {self.contact_id}: side must be 'port' or 'starboard', got {self.side!r}"
            )
            raise ValueError(msg)


def axis_difference_deg(a_deg: Any, b_deg: Any) -> np.ndarray:
    """Signed difference ``a - b`` of axes (angles modulo 180), degrees in [-90, 90)."""
    d = np.asarray(a_deg, dtype=np.float64) - np.asarray(b_deg, dtype=np.float64)
    return (d + 90.0) % 180.0 - 90.0


def orientation_to_bearing(orientation_deg: float, heading_deg: float, side: str) -> float:
    """Convert a snippet-frame axis orientation to a true bearing in [0, 180).

    Parameters
    ----------
    orientation_deg : float
        Axis angle from along track towards away-from-sonar, degrees.
    heading_deg : float
        Vehicle heading, degrees true.
    side : {"port", "starboard"}

    Returns
    -------
    float
        Axis bearing, degrees true, modulo 180 (an axis has no direction).
    """
    if side == "starboard":
        bearing = heading_deg + orientation_deg
    elif side == "port":
        bearing = heading_deg - orientation_deg
    else:
        msg = f"side must be 'port' or 'starboard', got {side!r}"
        raise ValueError(msg)
    return float(np.mod(bearing, 180.0))


def bearing_to_orientation(bearing_deg: Any, heading_deg: float, side: str) -> np.ndarray:
    """Inverse of :func:`orientation_to_bearing`: snippet-frame axis angles.

    Parameters
    ----------
    bearing_deg : float or ndarray
        Axis bearings, degrees true.
    heading_deg : float
        Vehicle heading, degrees true.
    side : {"port", "starboard"}

    Returns
    -------
    ndarray
        Axis angles from along track towards away-from-sonar, in [0, 180).
    """
    b = np.asarray(bearing_deg, dtype=np.float64)
    if side == "starboard":
        return np.mod(b - heading_deg, 180.0)
    if side == "port":
        return np.mod(heading_deg - b, 180.0)
    msg = f"side must be 'port' or 'starboard', got {side!r}"
    raise ValueError(msg)
