"""Builds the Feeny–Moon friction engine plugin (fjr_mj/feeny_moon_plugin.c) at install time.

Everything else is in pyproject.toml. The plugin is a C shared library (not a Python extension
module), compiled against the C headers that the MuJoCo wheel ships and linked to that wheel's
``libmujoco``; ``import fjr_mj`` loads it (see fjr_mj/plugin.py). The extension is
``optional=True`` so that an install without a C compiler completes; ``import fjr_mj`` then
stops with an error that says how to fix it, rather than running without friction.
"""

import glob
import os
import sys

from setuptools import Extension, setup


def _mujoco_dir() -> str | None:
    try:
        import mujoco
    except ImportError:
        return None
    return os.path.dirname(mujoco.__file__)


def _extensions() -> list[Extension]:
    root = _mujoco_dir()
    if root is None:
        return []
    include = os.path.join(root, "include")
    if sys.platform == "win32":
        libs = glob.glob(os.path.join(root, "mujoco*.lib"))
        link = libs[:1]
        args = ["/O2", "/fp:precise"]
    else:
        # the versioned library the wheel ships (libmujoco.so.X.Y.Z, or libmujoco.X.Y.Z.dylib)
        libs = sorted(glob.glob(os.path.join(root, "libmujoco*.so*")))
        libs += sorted(glob.glob(os.path.join(root, "libmujoco*.dylib")))
        # $ORIGIN/../mujoco: the wheel beside an installed fjr_mj; an editable install finds it
        # because fjr_mj/plugin.py loads the running wheel's libmujoco first.
        rpath = "@loader_path/../mujoco" if sys.platform == "darwin" else "$ORIGIN/../mujoco"
        link = libs[:1] + [f"-Wl,-rpath,{rpath}"]
        # no floating-point contraction: the same roundings as fjr_mj.friction.feeny_moon
        args = ["-O2", "-ffp-contract=off", "-std=c99"]
    if not os.path.isfile(os.path.join(include, "mujoco", "mjplugin.h")) or not libs:
        return []
    return [
        Extension(
            "fjr_mj._feeny_moon",
            ["fjr_mj/feeny_moon_plugin.c"],
            include_dirs=[include],
            extra_compile_args=args,
            extra_link_args=link,
            optional=True,
        )
    ]


# An editable install (`pip install -e .`) as a link tree rather than setuptools' default import
# hook: the hook is invisible to static type checkers (mypy, pyright), which then cannot find
# fjr_mj.controllers (mapped from the top-level controllers/ folder). The link tree is plain
# files on a static path. A new module file appears in it at the next `pip install -e .`.
# `--config-settings editable_mode=...` on pip's command line still chooses another mode.
setup(ext_modules=_extensions(), options={"editable_wheel": {"mode": "strict"}})
