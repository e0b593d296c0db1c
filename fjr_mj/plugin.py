"""Loading the ``fjr.feeny_moon`` engine plugin: MuJoCo's per-model form of the friction force.

The Feeny–Moon motor friction (:mod:`fjr_mj.friction`) is a passive-force engine plugin written
in C (``fjr_mj/feeny_moon_plugin.c``), built at install time against the MuJoCo wheel's headers
and linked to its ``libmujoco``; every model declares one instance per motor joint.
``import fjr_mj`` calls :func:`load` once (idempotent): ``libmujoco``, then the plugin, through
``ctypes``, without importing the ``mujoco`` Python package. A missing plugin, or one built
against other MuJoCo headers, raises :class:`PluginError` naming the fix. More:
docs/design.md, section 'The friction plugin'.
"""

from __future__ import annotations

import ctypes
import glob
import importlib.machinery
import importlib.util
import os
import sys
import threading
from pathlib import Path

__all__ = ["PLUGIN_NAME", "PluginError", "load", "library_path", "loaded"]

#: The name MJCF files use: ``<plugin plugin="fjr.feeny_moon">``.
PLUGIN_NAME = "fjr.feeny_moon"

_REINSTALL = (
    "reinstall fjr-mj so that the plugin is rebuilt against the MuJoCo now installed: "
    "`pip install --force-reinstall --no-deps --no-cache-dir fjr-mj`, or in a checkout "
    "`pip install -e .`"
)


class PluginError(ImportError):
    """The friction plugin cannot be loaded; the message says how to fix it."""


_LOCK = threading.Lock()
_LOADED: Path | None = None
_HANDLES: list[ctypes.CDLL] = []  # kept alive for the process


def library_path() -> Path | None:
    """The plugin library to load: ``$FJR_MJ_PLUGIN`` when set (another build of it), else the
    one built into the installed package; None when there is none."""
    override = os.environ.get("FJR_MJ_PLUGIN")
    if override:
        return Path(override) if Path(override).is_file() else None
    here = Path(__file__).resolve().parent
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        p = here / f"_feeny_moon{suffix}"
        if p.is_file():
            return p
    return None


def loaded() -> Path | None:
    """The plugin library this process loaded, or None before :func:`load`."""
    return _LOADED


def _mujoco_library() -> Path:
    spec = importlib.util.find_spec("mujoco")
    if spec is None or spec.origin is None:
        raise PluginError("fjr_mj needs the mujoco package: `pip install 'mujoco>=4.1,<4.2'`")
    root = Path(spec.origin).parent
    pattern = "mujoco*.dll" if sys.platform == "win32" else "libmujoco*"
    libs = sorted(p for p in glob.glob(str(root / pattern)) if not p.endswith((".lib", ".a")))
    if not libs:
        raise PluginError(f"no libmujoco found in the mujoco package at {root}; reinstall mujoco")
    return Path(libs[0])


def load() -> Path:
    """Register ``fjr.feeny_moon`` with MuJoCo, once per process; return the library's path.

    Raises:
        PluginError: the plugin was not built, cannot be loaded, or was built against another
            MuJoCo version; the message names the fix.
    """
    global _LOADED
    with _LOCK:
        if _LOADED is not None:
            return _LOADED
        path = library_path()
        if path is None:
            if os.environ.get("FJR_MJ_PLUGIN"):
                raise PluginError(
                    f"fjr_mj: FJR_MJ_PLUGIN={os.environ['FJR_MJ_PLUGIN']!r} is not a file; unset "
                    "it to use the plugin built into the package"
                )
            raise PluginError(
                "fjr_mj: the Feeny-Moon friction plugin (fjr_mj/_feeny_moon*.so) was not built. "
                "Building it needs a C compiler at install time (Debian/Ubuntu: `apt-get install "
                "gcc`; macOS: `xcode-select --install`). Then " + _REINSTALL + "."
            )
        mj_path = _mujoco_library()
        mode = getattr(ctypes, "RTLD_GLOBAL", 0)
        try:
            libmujoco = ctypes.CDLL(str(mj_path), mode=mode)
        except OSError as e:
            raise PluginError(f"fjr_mj: cannot load MuJoCo's library {mj_path}: {e}") from None
        libmujoco.mj_version.restype = ctypes.c_int
        running = int(libmujoco.mj_version())
        try:
            lib = ctypes.CDLL(str(path), mode=mode)
        except OSError as e:
            raise PluginError(
                f"fjr_mj: the friction plugin {path.name} does not load with the MuJoCo now "
                f"installed (version code {running}): {e}. It was most likely built against "
                "another MuJoCo; " + _REINSTALL + "."
            ) from None
        lib.fjr_feeny_moon_header_version.restype = ctypes.c_int
        built = int(lib.fjr_feeny_moon_header_version())
        if built != running:
            raise PluginError(
                f"fjr_mj: the friction plugin was built against MuJoCo headers {built} but MuJoCo "
                f"{running} is running; its mjModel/mjData layout may differ. " + _REINSTALL + "."
            )
        libmujoco.mjp_getPlugin.restype = ctypes.c_void_p
        libmujoco.mjp_getPlugin.argtypes = [ctypes.c_char_p, ctypes.c_void_p]
        if not libmujoco.mjp_getPlugin(PLUGIN_NAME.encode(), None):
            raise PluginError(
                f"fjr_mj: {path.name} loaded but did not register {PLUGIN_NAME!r}; " + _REINSTALL
            )
        _HANDLES.extend((libmujoco, lib))
        _LOADED = path
        return path
