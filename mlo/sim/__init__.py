"""The survey simulator: ground-truthed sidescan data, richer than the classifier's model.

- :mod:`mlo.sim.solids`: true 3-D solids with analytic ray intersection;
- :mod:`mlo.sim.scene`: seabed (slope, roughness, ripples, sediment patches,
  reflectivity and K texture) and objects (mines and hard clutter);
- :mod:`mlo.sim.relief`: rock outcrops (ledges, mounds), boulder fields, sand waves;
- :mod:`mlo.sim.families`: :data:`SEABED_FAMILIES`, seabeds of one character
  drawn at random (``survey_spec(seed=..., family=...)``);
- :mod:`mlo.sim.render`: image formation by ray casting (sub-beams, occlusion,
  Lambert + specular backscatter, beam pattern, losses, imperfect TVG, speckle, noise);
- :mod:`mlo.sim.view`: :func:`simulate_view`, one object in the snippet frame with true masks;
- :mod:`mlo.sim.survey`: lawn-mower plans, vehicle motion, navigation error;
- :mod:`mlo.sim.truth`: where each object lies in each leg (from the true track)
  and the echo it gave there;
- :mod:`mlo.sim.simulate`: :func:`default_survey`, :func:`survey_spec`,
  :func:`simulate_survey`;
- :mod:`mlo.sim.io`: legs as XTF files and truth.json.

Submodules are imported on first use of the names below.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "SEABED_FAMILIES",
    "SimView",
    "SonarSpec",
    "SurveyResult",
    "SurveySpec",
    "default_survey",
    "simulate_survey",
    "simulate_view",
    "survey_spec",
]

_LAZY = {
    "SEABED_FAMILIES": "mlo.sim.families",
    "SimView": "mlo.sim.view",
    "simulate_view": "mlo.sim.view",
    "SonarSpec": "mlo.sim.render",
    "SurveySpec": "mlo.sim.survey",
    "SurveyResult": "mlo.sim.simulate",
    "default_survey": "mlo.sim.simulate",
    "simulate_survey": "mlo.sim.simulate",
    "survey_spec": "mlo.sim.simulate",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    msg = f"module 'mlo.sim' has no attribute {name!r}"
    raise AttributeError(msg)


def __dir__() -> list[str]:
    return sorted(__all__)
