"""The Taylor-series nonlinear H∞ controllers, re-exported from the modules of each part.

- :mod:`fjr_mj.controllers.hinf_game`: the game construction, the compiled laws, the shared
  settings;
- :mod:`fjr_mj.controllers.fl_hinf`: ``fl_hinf``, the paper's proposal;
- :mod:`fjr_mj.controllers.nl_hinf`: ``nl_hinf``, the paper's comparator;
- :mod:`fjr_mj.controllers.integral`: their integral state and its anti-windup.
"""

from __future__ import annotations

from fjr_mj.controllers.fl_hinf import FLHinfController, FLHinfSettings
from fjr_mj.controllers.hinf_game import (
    GameDesign,
    GameSettings,
    PolynomialLaw,
    RowLaws,
    chain_drift,
    design_game,
)
from fjr_mj.controllers.nl_hinf import NLHinfController, NLHinfSettings

__all__ = [
    "PolynomialLaw",
    "RowLaws",
    "GameDesign",
    "GameSettings",
    "design_game",
    "chain_drift",
    "FLHinfSettings",
    "FLHinfController",
    "NLHinfSettings",
    "NLHinfController",
]
