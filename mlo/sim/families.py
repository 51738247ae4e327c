"""Seabed families: seabeds of one character drawn at random, for held-out test surveys.

:data:`SEABED_FAMILIES` maps a family name to a function ``(rng, extent_m) ->
SeabedSpec`` that draws every parameter from the family's ranges (so two seeds
of one family differ); :func:`seabed_family` checks the name first. A detector
can be calibrated on some families and reported on the others. The ranges:

``flat_sand``
    Sand; roughness 1-3 cm rms (correlation 0.6-1.5 m); reflectivity variation
    0.5-1.5 dB; slope 0-2 %.
``rippled``
    Sand; 1-3 analytic ripple fields (wavelength 0.5-1.2 m, amplitude 1-4 cm,
    discs of radius 40-120 m) under 2-4 gridded sand-wave fields (wavelength
    log-uniform 1-15 m, amplitude 1-3 % of it, crests within 35 degrees of one
    bearing, discs of radius 50-150 m); slope 0-3 %.
``mud``
    Mud with 3-6 sand or gravel patches, or sand with 3-6 mud patches (even
    odds); patch radius log-uniform 5-60 m, soft edge 1-15 m, outline
    irregularity 0.1-0.4; slope 0-5 %.
``rock_outcrop``
    Sand or gravel with 1-3 rock outcrops (radius 25-60 m, edge 2-8 m,
    irregularity 0.15-0.4; 2-6 ledges 0.2-1.0 m high, riser 0.1-0.25 m, meander
    0.5-2 m; mounds 0.005-0.02 per m2, 2-6 m wide, 0.3-1.5 m high), half the
    time a thin boulder apron (0.002-0.01 per m2) around the first; slope 0-5 %.
``boulder_field``
    Sand or gravel strewn everywhere with boulders (0.01-0.03 per m2, diameters
    0.3 m to 1.0-2.0 m) and 1-3 denser boulder fields of gravel (radius 30-70 m,
    irregularity 0.15-0.4, density log-uniform 0.05-0.2 per m2, diameters 0.3 m
    to 1.5-2.0 m); slope 0-3 %.
``mixed``
    Sand with 2-4 mud patches (as ``mud``), a gravel patch, a ripple field with
    1-2 sand waves, one rock outcrop and one boulder field of radius 15-35 m;
    slope 0-4 %.

Every family draws roughness 1-3 cm rms (0.6 of it on ``rippled``, 0.5 on ``mud``)
with correlation 0.6-1.5 m, K-texture correlation 0.08-0.16 m and reflectivity
variation 0.5-1.5 dB, and a plane of random direction. Region centres lie in the
central 60 % of the extent (where a survey looks).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType

import numpy as np

from mlo.sim.relief import BoulderField, Outcrop
from mlo.sim.scene import RippleField, SeabedSpec, SedimentPatch

__all__ = ["SEABED_FAMILIES", "seabed_family"]

Extent = tuple[float, float, float, float]
FamilyFn = Callable[[np.random.Generator, Extent], SeabedSpec]


def _slope(rng: np.random.Generator, max_grade: float) -> tuple[float, float]:
    """A plane of random direction and a grade uniform in [0, max_grade] (dz/dx, dz/dy)."""
    grade = rng.uniform(0.0, max_grade)
    direction = rng.uniform(0.0, 2.0 * np.pi)
    return (float(grade * np.sin(direction)), float(grade * np.cos(direction)))


def _point(rng: np.random.Generator, extent_m: Extent, frac: float = 0.6) -> tuple[float, float]:
    """A point uniform in the central ``frac`` of the extent."""
    xmin, xmax, ymin, ymax = extent_m
    cx, cy, hx, hy = (xmin + xmax) / 2, (ymin + ymax) / 2, (xmax - xmin) / 2, (ymax - ymin) / 2
    return (float(cx + frac * hx * rng.uniform(-1, 1)), float(cy + frac * hy * rng.uniform(-1, 1)))


def _loguniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(lo * (hi / lo) ** rng.uniform())


def _common(rng: np.random.Generator, extent_m: Extent, max_grade: float) -> dict:
    """Fields every family draws: extent, slope, roughness, texture, reflectivity variation."""
    return {
        "extent_m": tuple(float(v) for v in extent_m),
        "slope": _slope(rng, max_grade),
        "roughness_rms_m": float(rng.uniform(0.01, 0.03)),
        "roughness_corr_m": float(rng.uniform(0.6, 1.5)),
        "texture_corr_m": float(rng.uniform(0.08, 0.16)),
        "reflectivity_variation_db": float(rng.uniform(0.5, 1.5)),
    }


def _patches(rng: np.random.Generator, extent_m: Extent, n: int, kinds: tuple[str, ...]):
    return tuple(
        SedimentPatch(
            center_m=_point(rng, extent_m),
            radius_m=_loguniform(rng, 5.0, 60.0),
            kind=kinds[i % len(kinds)],
            edge_m=float(rng.uniform(1.0, 15.0)),
            irregularity=float(rng.uniform(0.1, 0.4)),
        )
        for i in range(n)
    )


def _ripples(rng: np.random.Generator, extent_m: Extent, n: int) -> tuple[RippleField, ...]:
    return tuple(
        RippleField(
            center_m=_point(rng, extent_m),
            radius_m=float(rng.uniform(40.0, 120.0)),
            wavelength_m=float(rng.uniform(0.5, 1.2)),
            amplitude_m=float(rng.uniform(0.01, 0.04)),
            crest_bearing_deg=float(rng.uniform(0.0, 180.0)),
            asymmetry=float(rng.uniform(0.0, 0.4)),
            sinuosity=float(rng.uniform(0.1, 0.3)),
            edge_m=float(rng.uniform(5.0, 15.0)),
        )
        for _ in range(n)
    )


def _sand_waves(
    rng: np.random.Generator, extent_m: Extent, n: int, radius_m: tuple[float, float]
) -> tuple[RippleField, ...]:
    bearing = rng.uniform(0.0, 180.0)
    waves = []
    for _ in range(n):
        wavelength = _loguniform(rng, 1.0, 15.0)
        waves.append(
            RippleField(
                center_m=_point(rng, extent_m),
                radius_m=float(rng.uniform(*radius_m)),
                wavelength_m=wavelength,
                amplitude_m=float(wavelength * rng.uniform(0.01, 0.03)),
                crest_bearing_deg=float((bearing + rng.uniform(-35.0, 35.0)) % 180.0),
                asymmetry=float(rng.uniform(0.0, 0.5)),
                sinuosity=float(rng.uniform(0.05, 0.25)),
                edge_m=float(rng.uniform(8.0, 20.0)),
            )
        )
    return tuple(waves)


def _outcrop(rng: np.random.Generator, extent_m: Extent, radius_m: tuple[float, float]) -> Outcrop:
    return Outcrop(
        center_m=_point(rng, extent_m),
        radius_m=float(rng.uniform(*radius_m)),
        edge_m=float(rng.uniform(2.0, 8.0)),
        irregularity=float(rng.uniform(0.15, 0.4)),
        n_ledges=int(rng.integers(2, 7)),
        ledge_height_m=(0.2, 1.0),
        ledge_width_m=float(rng.uniform(0.1, 0.25)),
        ledge_meander_m=float(rng.uniform(0.5, 2.0)),
        mound_density_per_m2=float(rng.uniform(0.005, 0.02)),
        mound_size_m=(2.0, 6.0),
        mound_height_m=(0.3, 1.5),
    )


def _boulders(
    rng: np.random.Generator,
    extent_m: Extent,
    radius_m: tuple[float, float],
    density: tuple[float, float] = (0.05, 0.2),
    center_m: tuple[float, float] | None = None,
) -> BoulderField:
    return BoulderField(
        center_m=_point(rng, extent_m) if center_m is None else center_m,
        radius_m=float(rng.uniform(*radius_m)),
        edge_m=float(rng.uniform(3.0, 10.0)),
        irregularity=float(rng.uniform(0.15, 0.4)),
        kind="gravel",
        density_per_m2=_loguniform(rng, *density),
        diameter_m=(0.3, float(rng.uniform(1.5, 2.0))),
    )


def flat_sand(rng: np.random.Generator, extent_m: Extent) -> SeabedSpec:
    """Sand with roughness and slow reflectivity variation only (slope up to 2 %)."""
    return SeabedSpec(base="sand", family="flat_sand", **_common(rng, extent_m, 0.02))


def rippled(rng: np.random.Generator, extent_m: Extent) -> SeabedSpec:
    """Sand with 1-3 ripple fields and 2-4 sand-wave fields (slope up to 3 %)."""
    common = _common(rng, extent_m, 0.03)
    common["roughness_rms_m"] *= 0.6
    return SeabedSpec(
        base="sand",
        family="rippled",
        ripples=_ripples(rng, extent_m, int(rng.integers(1, 4))),
        sand_waves=_sand_waves(rng, extent_m, int(rng.integers(2, 5)), (50.0, 150.0)),
        **common,
    )


def mud(rng: np.random.Generator, extent_m: Extent) -> SeabedSpec:
    """Mud with sand/gravel patches or sand with mud patches, of varied sizes (slope up to 5 %)."""
    common = _common(rng, extent_m, 0.05)
    common["roughness_rms_m"] *= 0.5
    base, kinds = ("mud", ("sand", "sand", "gravel")) if rng.uniform() < 0.5 else ("sand", ("mud",))
    n = int(rng.integers(3, 7))
    return SeabedSpec(base=base, family="mud", patches=_patches(rng, extent_m, n, kinds), **common)


def rock_outcrop(rng: np.random.Generator, extent_m: Extent) -> SeabedSpec:
    """Sand or gravel with 1-3 rock outcrops (ledges, mounds), maybe a boulder apron."""
    common = _common(rng, extent_m, 0.05)
    base = "gravel" if rng.uniform() < 0.4 else "sand"
    outcrops = tuple(_outcrop(rng, extent_m, (25.0, 60.0)) for _ in range(rng.integers(1, 4)))
    aprons = ()
    if rng.uniform() < 0.5:
        first = outcrops[0]
        aprons = (
            _boulders(
                rng,
                extent_m,
                (first.radius_m + 5.0, first.radius_m + 20.0),
                density=(0.002, 0.01),
                center_m=first.center_m,
            ),
        )
    return SeabedSpec(
        base=base, family="rock_outcrop", outcrops=outcrops, boulder_fields=aprons, **common
    )


def boulder_field(rng: np.random.Generator, extent_m: Extent) -> SeabedSpec:
    """Sand or gravel strewn with boulders, denser in 1-3 fields (slope up to 3 %)."""
    common = _common(rng, extent_m, 0.03)
    base = "gravel" if rng.uniform() < 0.4 else "sand"
    xmin, xmax, ymin, ymax = extent_m
    everywhere = BoulderField(
        center_m=((xmin + xmax) / 2, (ymin + ymax) / 2),
        radius_m=float(np.hypot(xmax - xmin, ymax - ymin)),
        edge_m=1.0,
        irregularity=0.0,
        kind=base,
        density_per_m2=float(rng.uniform(0.01, 0.03)),
        diameter_m=(0.3, float(rng.uniform(1.0, 2.0))),
    )
    fields = tuple(_boulders(rng, extent_m, (30.0, 70.0)) for _ in range(rng.integers(1, 4)))
    return SeabedSpec(
        base=base, family="boulder_field", boulder_fields=(everywhere, *fields), **common
    )


def mixed(rng: np.random.Generator, extent_m: Extent) -> SeabedSpec:
    """Sand with mud and gravel patches, ripples and sand waves, an outcrop, a boulder field."""
    common = _common(rng, extent_m, 0.04)
    n_mud = int(rng.integers(2, 5))
    patches = (*_patches(rng, extent_m, n_mud, ("mud",)), *_patches(rng, extent_m, 1, ("gravel",)))
    return SeabedSpec(
        base="sand",
        family="mixed",
        patches=patches,
        ripples=_ripples(rng, extent_m, 1),
        sand_waves=_sand_waves(rng, extent_m, int(rng.integers(1, 3)), (30.0, 80.0)),
        outcrops=(_outcrop(rng, extent_m, (15.0, 35.0)),),
        boulder_fields=(_boulders(rng, extent_m, (15.0, 35.0)),),
        **common,
    )


#: Family name -> ``(rng, extent_m) -> SeabedSpec`` (read-only).
SEABED_FAMILIES: Mapping[str, FamilyFn] = MappingProxyType(
    {
        "flat_sand": flat_sand,
        "rippled": rippled,
        "mud": mud,
        "rock_outcrop": rock_outcrop,
        "boulder_field": boulder_field,
        "mixed": mixed,
    }
)


def seabed_family(name: str, rng: np.random.Generator, extent_m: Extent) -> SeabedSpec:
    """Draw a seabed of a family of :data:`SEABED_FAMILIES`.

    Parameters
    ----------
    name : str
        Family name.
    rng : numpy.random.Generator
        Draws the family's parameters.
    extent_m : (float, float, float, float)
        Scene extent (xmin, xmax, ymin, ymax), metres.

    Returns
    -------
    SeabedSpec
        With ``family == name``.

    Raises
    ------
    ValueError
        If ``name`` is not a family (the message lists them).
    """
    if name not in SEABED_FAMILIES:
        msg = f"unknown seabed family {name!r}; valid: {sorted(SEABED_FAMILIES)}"
        raise ValueError(msg)
    return SEABED_FAMILIES[name](rng, extent_m)
