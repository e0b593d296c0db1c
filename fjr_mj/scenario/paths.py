"""Where a scenario is read from (a file or a built-in name) and where outputs may go."""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path
from typing import Any

from fjr_mj.errors import ScenarioError

__all__ = ["builtin_scenarios", "locate_scenario", "resolve_scenario_path", "validate_out_path"]


def _root() -> Any:
    return importlib.resources.files("fjr_mj.scenarios")


def builtin_scenarios() -> list[str]:
    """Names of the packaged scenarios (``examples/step_pd``, ...), sorted."""
    out: list[str] = []

    def walk(node: Any, prefix: str) -> None:
        for child in node.iterdir():
            if child.is_dir() and not child.name.startswith(("_", ".")):
                walk(child, f"{prefix}{child.name}/")
            elif child.name.endswith((".yaml", ".yml")):
                out.append(prefix + child.name.rsplit(".", 1)[0])

    walk(_root(), "")
    return sorted(out)


def _checked_text(name: str | os.PathLike[str], what: str) -> str:
    text = os.fspath(name)
    if not isinstance(text, str) or not text.strip():
        raise ScenarioError(f"{what}: expected a path, got an empty one ({text!r})")
    if "\x00" in text:
        raise ScenarioError(f"{what}: {text!r} is not a valid path (it holds a NUL character)")
    return text


def locate_scenario(name: str | os.PathLike[str]) -> tuple[Any, str]:
    """``(readable node, source for messages)`` of a scenario file or built-in name.

    A path that exists is read as it is; otherwise ``.yaml`` and ``.yml`` are tried, then the
    packaged scenarios (``examples/step_pd``; the node is then a Traversable).

    Raises:
        ScenarioError: an empty path, a folder, not a regular file, or nothing of that name.
    """
    text = _checked_text(name, "scenario")
    stem = text.rstrip("/\\") or text
    for cand in (Path(text), Path(stem + ".yaml"), Path(stem + ".yml")):
        if cand.is_file():
            return cand, str(cand)
        if cand.is_dir():
            raise ScenarioError(f"{cand}: is a folder; expected a scenario YAML file")
        if cand.exists():
            raise ScenarioError(f"{cand}: not a regular file; expected a scenario YAML file")
    rel = stem.replace("\\", "/").strip("/")
    root = _root()
    for suffix in ("", ".yaml", ".yml"):
        node = root.joinpath(*(rel + suffix).split("/"))
        if node.is_file():
            return node, text  # a Traversable (works from a zip too); the source is the name
    names = builtin_scenarios()
    inside = [s for s in names if s.startswith(rel + "/")]
    if inside:
        raise ScenarioError(
            f"{text}: is a folder of built-in scenarios; pick one: {', '.join(inside)}"
        )
    raise ScenarioError(
        f"{text}: no such scenario file, and not a built-in scenario; built-in scenarios: "
        f"{', '.join(names) or '(none)'}"
    )


def resolve_scenario_path(name: str | os.PathLike[str]) -> Path:
    """A file path, or a built-in name (``examples/step_pd``, suffix optional) -> its path.

    Raises:
        ScenarioError: as :func:`locate_scenario`.
    """
    node, _ = locate_scenario(name)
    return Path(str(node))


def validate_out_path(path: str | os.PathLike[str]) -> Path:
    """The ``--out`` folder as a Path, checked before anything is run or written.

    It may exist (as a folder) or not (it is created later); nothing is created here.

    Raises:
        ScenarioError: an empty path, a NUL character, an existing file, or a file where one
            of its parent folders would have to be.
        OutputError: a name in it, or the whole path, too long for the file system.
    """
    from fjr_mj.outdir import check_path_limits

    out = Path(_checked_text(path, "--out"))
    check_path_limits(out)  # OutputError: a name or the path too long for the file system
    if out.exists() and not out.is_dir():
        raise ScenarioError(f"--out {out}: exists and is not a folder; give a folder path")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ScenarioError(
                    f"--out {out}: {parent} is a file, so the folder cannot be created there"
                )
            break
    return out
