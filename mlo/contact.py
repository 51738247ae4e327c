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

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "CLASSES",
    "ClassFit",
    "Contact",
    "ContactGeometry",
    "axis_difference_deg",
    "orientation_to_bearing",
]

#: The shape classes searched by the classifier (the frame adds "clutter").
CLASSES: tuple[str, str, str] = ("cylinder", "sphere", "cone")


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


@dataclass
class ClassFit:
    """The best fit of one shape class to a contact's shadow.

    Attributes
    ----------
    hausdorff_m : float
        Best Hausdorff distance found, metres (inf when the class was skipped).
    params : dict of str to float
        Best parameters (``radius_m``, ``length_m``, ``orientation_deg``, ``burial_m``,
        ``top_radius_m``, ``height_m`` as apply to the class).
    omega_haus, omega_par, omega_high, omega_final : float
        Membership factors and their product.
    n_evaluated : int
        Synthetic shadows simulated for this class.
    skipped : str or None
        Why the search was skipped (e.g. ``"cheap factors zero"``), or None.
    """

    hausdorff_m: float
    params: dict[str, float]
    omega_haus: float
    omega_par: float
    omega_high: float
    omega_final: float
    n_evaluated: int = 0
    skipped: str | None = None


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
        Per class of :data:`CLASSES`, after classification.
    mass : ndarray, shape (16,) or None
        Mass function over bitmask subsets of the frame (see :mod:`mlo.evidence`).
    info : dict
        Anything else a stage wants to record (detection scores, elongation, ...).
    provenance : list of dict
        One record per stage that touched the contact.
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
