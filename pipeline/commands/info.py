"""``mlo info FILE``: summarise an XTF leg (sonar, channels, pings, range, frequency,
navigation coverage and repairs, time span, extent).

Only headers and navigation are read (the intensity stays lazy), so it is quick
even on multi-GB files.
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pyproj
import xarray as xr

from mlo.io import NavigationRepairWarning, SonarDataWarning, open_leg

__all__ = ["add_arguments", "run", "summarise"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``mlo info``."""
    parser.add_argument("file", type=Path, help="XTF file")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def summarise(leg: xr.Dataset, *, notes: list[str] | None = None) -> dict[str, Any]:
    """The figures ``mlo info`` prints, from a Leg opened by :func:`mlo.io.open_leg`.

    Parameters
    ----------
    leg : xarray.Dataset
        A Leg as returned by ``open_leg`` (its attrs carry the file-level facts).
    notes : list of str, optional
        Warnings issued while opening, reported verbatim.

    Returns
    -------
    dict
        JSON-serialisable summary (units in the key names).
    """
    a = leg.attrs
    n_leg = int(leg.sizes["ping"])
    n_file = int(a["n_pings_file"])
    repaired = int(a["nav_pings_repaired"])
    dropped = int(a["nav_pings_dropped"])
    with_fix = n_file - dropped - repaired
    lat = leg["lat"].values
    lon = leg["lon"].values
    time = leg["time"].values
    span_s = float((time[-1] - time[0]) / np.timedelta64(1, "ns")) * 1e-9
    track_m = float(pyproj.Geod(ellps="WGS84").line_length(lon, lat)) if n_leg > 1 else 0.0
    n_samples = int(leg.sizes["sample"])
    return {
        "file": a["source"],
        "file_size_bytes": Path(a["source"]).stat().st_size,
        "leg_id": a["leg_id"],
        "sonar": a["sonar"],
        "recording_program": a.get("recording_program", ""),
        "channels_in_file": int(a["n_channels"]),
        "channel_types": a["channel_types"],
        "port_channel": f"{a['port_channel']} ({a['port_channel_name']})",
        "starboard_channel": f"{a['starboard_channel']} ({a['starboard_channel_name']})",
        "pings_in_file": n_file,
        "pings_in_leg": n_leg,
        "samples_per_side": n_samples,
        "sample_format": a["sample_format"],
        "slant_range_max_m": float(a["slant_range_max_m"]),
        "sample_spacing_m": float(np.median(np.diff(leg["slant_range"].values)))
        if n_samples > 1
        else float(a["slant_range_max_m"]),
        "sound_speed_m_s": float(a["sound_speed_m_s"]),
        "frequency_hz": float(a["frequency_hz"]),
        "nav_units": "lat/lon" if a["nav_units"] == 3 else f"projected ({a.get('nav_crs', '?')})",
        "nav_source": a["nav_source"],
        "nav_pings_with_fix": with_fix,
        "nav_coverage": with_fix / n_file,
        "nav_pings_repaired": repaired,
        "nav_pings_dropped": dropped,
        "nav_interpolation": a["nav_interpolation"],
        "time_start": str(time[0].astype("datetime64[ms]")),
        "time_end": str(time[-1].astype("datetime64[ms]")),
        "duration_s": span_s,
        "ping_rate_hz": (n_leg - 1) / span_s if span_s > 0 else float("nan"),
        "lat_min": float(lat.min()),
        "lat_max": float(lat.max()),
        "lon_min": float(lon.min()),
        "lon_max": float(lon.max()),
        "track_length_m": track_m,
        "altitude_min_m": float(leg["altitude"].min()),
        "altitude_max_m": float(leg["altitude"].max()),
        "depth_min_m": float(leg["depth"].min()),
        "depth_max_m": float(leg["depth"].max()),
        "speed_mean_m_s": float(leg["speed"].mean()),
        "nonfinite_samples": int(a["nonfinite_samples"]),
        "packets": a["packet_counts"],
        "notes": list(notes or []),
    }


def _text(s: dict[str, Any]) -> str:
    lines = [
        f"file        {s['file']} ({s['file_size_bytes'] / 1e6:.1f} MB), leg id {s['leg_id']}",
        f"sonar       {s['sonar']} (recorded by {s['recording_program'] or 'unknown'})",
        f"channels    {s['channels_in_file']} in file (types {s['channel_types']}; "
        "1 = port, 2 = starboard); "
        f"port = channel {s['port_channel']}, starboard = channel {s['starboard_channel']}",
        f"pings       {s['pings_in_leg']} in the leg of {s['pings_in_file']} in the file; "
        f"{s['samples_per_side']} samples per side ({s['sample_format']})",
        f"range       slant range {s['slant_range_max_m']:.2f} m, sample spacing "
        f"{100 * s['sample_spacing_m']:.2f} cm, sound speed {s['sound_speed_m_s']:.1f} m/s",
        f"frequency   {s['frequency_hz'] / 1000:g} kHz",
        f"navigation  {s['nav_units']} from {s['nav_source']} position; fixes on "
        f"{s['nav_pings_with_fix']} of {s['pings_in_file']} pings "
        f"({100 * s['nav_coverage']:.1f}%); "
        f"repaired {s['nav_pings_repaired']} (interpolated in {s['nav_interpolation']}), "
        f"dropped {s['nav_pings_dropped']} at the ends",
        f"time        {s['time_start']} .. {s['time_end']} UTC ({s['duration_s']:.1f} s, "
        f"{s['ping_rate_hz']:.2f} pings/s)",
        f"extent      lat {s['lat_min']:.6f} .. {s['lat_max']:.6f}, lon {s['lon_min']:.6f} .. "
        f"{s['lon_max']:.6f}; track {s['track_length_m']:.1f} m",
        f"vehicle     altitude {s['altitude_min_m']:.2f} .. {s['altitude_max_m']:.2f} m, depth "
        f"{s['depth_min_m']:.2f} .. {s['depth_max_m']:.2f} m, mean speed "
        f"{s['speed_mean_m_s']:.2f} m/s",
        f"packets     {s['packets']}",
    ]
    if s["nonfinite_samples"]:
        lines.append(f"samples     {s['nonfinite_samples']} non-finite samples")
    lines.extend(f"note        {note}" for note in s["notes"])
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Print the summary of ``args.file``; 0 on success (errors propagate as MLOError)."""
    with warnings.catch_warnings(record=True) as caught:
        # Only the repair warnings are collected, to be printed as notes; anything else
        # is re-issued unchanged below.
        warnings.simplefilter("always", NavigationRepairWarning)
        warnings.simplefilter("always", SonarDataWarning)
        leg = open_leg(args.file)
    notes = []
    for w in caught:
        if issubclass(w.category, (NavigationRepairWarning, SonarDataWarning)):
            notes.append(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    summary = summarise(leg, notes=notes)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(_text(summary))
    return 0
