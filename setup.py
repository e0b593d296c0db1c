"""Optional native extension: the Feeny–Moon passive callback in C (fjr_mj/_friction_native.c).

Everything else is in pyproject.toml. The extension is ``optional=True``: without a compiler
(or without the MuJoCo headers) the build goes on and fjr_mj.friction uses its Python hook.
"""

import os
import sys

from setuptools import Extension, setup


def _extensions() -> list[Extension]:
    try:
        import mujoco  # the wheel ships its C headers; only struct fields are used (no linking)
    except ImportError:
        return []
    include = os.path.join(os.path.dirname(mujoco.__file__), "include")
    if not os.path.isfile(os.path.join(include, "mujoco", "mjdata.h")):
        return []
    # no FMA contraction: the same roundings as the Python hook's arithmetic
    args = ["/fp:precise"] if sys.platform == "win32" else ["-O2", "-ffp-contract=off"]
    return [
        Extension(
            "fjr_mj._friction_native",
            ["fjr_mj/_friction_native.c"],
            include_dirs=[include],
            extra_compile_args=args,
            optional=True,
        )
    ]


setup(ext_modules=_extensions())
