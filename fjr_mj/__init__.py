"""fjr_mj: a MuJoCo testbed for flexible-joint robots (FJR) and their controllers.

Importing the package registers the ``fjr.feeny_moon`` friction engine plugin with MuJoCo
(:mod:`fjr_mj.plugin`), so that every fjr_mj model, ``models/single_link.xml`` included, has its
friction wherever it is loaded. Public names are imported lazily, and the plugin is loaded
through ``ctypes``, so that ``import fjr_mj.controllers.hji`` (pure maths) does not pull in the
``mujoco`` Python package. The workflow (:func:`run_scenario`, :func:`simulate`,
:func:`build_controller`, :func:`preset`, :class:`BatchSimulator` ...) is in the README, "From
Python"; the design in docs/design.md, section 'Architecture'.
"""

import importlib as _importlib
import os as _os
import typing as _typing

# pyproject maps fjr_mj.controllers, fjr_mj.models and fjr_mj.scenarios from the top-level
# controllers/, models/ and scenarios/ folders. When Python finds this package in a source
# checkout rather than through the install (the checkout's root first on sys.path, as with
# `python -m pytest` run there), look for those subpackages at the root too.
_ROOT = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if not _os.path.isdir(_os.path.join(_os.path.dirname(__file__), "controllers")) and _os.path.isfile(
    _os.path.join(_ROOT, "controllers", "__init__.py")
):
    __path__.append(_ROOT)  # type: ignore[name-defined]  # noqa: F821 (the package's own path)

from fjr_mj import plugin as _plugin  # noqa: E402 (after the path above)

__version__ = "0.1.0"

_plugin.load()

_EXPORTS: dict[str, str] = {
    "FjrError": "fjr_mj.errors",
    "ParameterError": "fjr_mj.errors",
    "ScenarioError": "fjr_mj.errors",
    "InfeasibleError": "fjr_mj.errors",
    "RobotParams": "fjr_mj.params",
    "LinkParams": "fjr_mj.params",
    "JointParams": "fjr_mj.params",
    "MotorParams": "fjr_mj.params",
    "FrictionParams": "fjr_mj.params",
    "WorldParams": "fjr_mj.params",
    "preset": "fjr_mj.params",
    "PRESETS": "fjr_mj.params",
    "TOLERANCES": "fjr_mj.params",
    # the workflow: scenario file -> runs -> results
    "load_scenario": "fjr_mj.scenario",
    "parse_scenario": "fjr_mj.scenario",
    "expand": "fjr_mj.scenario",
    "run_scenario": "fjr_mj.workflow",
    "Loaded": "fjr_mj.scenario",
    "run_all": "fjr_mj.sweep",
    # one closed loop, or many in lock-step
    "simulate": "fjr_mj.simulator",
    "Simulator": "fjr_mj.simulator",
    "BatchSimulator": "fjr_mj.simulator",
    "SimResult": "fjr_mj.simulator",
    "RunStatus": "fjr_mj.simulator",
    "Impact": "fjr_mj.simulator",
    "Load": "fjr_mj.simulator",
    "build_controller": "fjr_mj.controllers.registry",
    "CONTROLLERS": "fjr_mj.controllers.registry",
    "Measurement": "fjr_mj.controllers.base",
    "ReferenceSample": "fjr_mj.controllers.base",
    "StepReference": "fjr_mj.reference",
    "SmoothStepReference": "fjr_mj.reference",
    "SineReference": "fjr_mj.reference",
    "MultisineReference": "fjr_mj.reference",
    "compute_metrics": "fjr_mj.metrics",
    # the models
    "build_model": "fjr_mj.model",
    "build_spec": "fjr_mj.model",
    "single_link_xml_path": "fjr_mj.model",
    "feeny_moon": "fjr_mj.friction",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> _typing.Any:
    """A public name of :data:`__all__`, imported from its module on first use."""
    if name in _EXPORTS:
        return getattr(_importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'fjr_mj' has no attribute {name!r}")


def __dir__() -> list[str]:
    """The public API only: :data:`__all__` and ``__version__`` (no helper imports)."""
    return sorted([*__all__, "__version__"])
