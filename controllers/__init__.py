"""fjr_mj.controllers: control laws for flexible-joint robots and the maths behind them.

The maths (polynomial algebra, H-infinity Riccati, Taylor-series HJI) imports no MuJoCo. Names
are re-exported lazily, so importing one submodule never pulls in the others.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    # controller protocol (scalar and batch)
    "Controller": "base",
    "Measurement": "base",
    "ReferenceSample": "base",
    "BatchController": "base",
    "BatchMeasurement": "base",
    "BatchReference": "base",
    "as_batch_controller": "base",
    # registry of control laws by YAML type
    "CONTROLLERS": "registry",
    "ControllerType": "registry",
    "build_controller": "registry",
    "register": "registry",
    # Taylor-series HJI (paper eq. 35-39)
    "PolynomialGame": "hji",
    "HJISolution": "hji",
    "solve_hji": "hji",
    "kron_sum_solve": "hji",
    "kron_sum_matrix": "hji",
    # H-infinity Riccati (degree 2)
    "HinfCareResult": "riccati",
    "GammaMinResult": "riccati",
    "hinf_care": "riccati",
    "gamma_min": "riccati",
    "gamma_vector": "riccati",
    # polynomial algebra
    "TaylorPoly": "polynomial",
    "variables": "polynomial",
    "stack": "polynomial",
    "kron_power": "polynomial",
    "kron_eval": "polynomial",
    "kron_jacobian": "polynomial",
    "kron_product": "polynomial",
    "symmetrize": "polynomial",
    "monomial_exponents": "polynomial",
    "kron_to_monomials": "polynomial",
    "monomials_to_kron": "polynomial",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
