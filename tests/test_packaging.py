"""Packaging contract: import names, shipped data and plugin, no MuJoCo in the control maths,
the public API and ``python -m fjr_mj``."""

from __future__ import annotations

import ast
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(code: str) -> str:
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd="/"
    )
    return out.stdout.strip()


@pytest.mark.parametrize(
    "module",
    ["fjr_mj", "fjr_mj.params", "fjr_mj.friction", "fjr_mj.controllers.registry"]
    + [
        f"fjr_mj.controllers.{m}"
        for m in (
            "base",
            "pd",
            "chain",
            "polynomial",
            "riccati",
            "hji",
            "feedback_linearization",
            "outer",
            "fl",
            "lqr",
            "uncertainty",
            "linearization",
            "integral",
            "hinf_game",
            "fl_hinf",
            "nl_hinf",
            "hinf",
        )
        if (ROOT / "controllers" / f"{m}.py").exists()
    ],
)
def test_control_maths_does_not_import_mujoco(module: str) -> None:
    assert _run(f"import sys, {module}; print('mujoco' in sys.modules)") == "False"


def _private_imports(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, "from M import _x") for each single-underscore name imported from fjr_mj, in the
    module's code and in code it holds in strings (a subprocess snippet: each line of a string,
    f-strings' literal parts included, that parses as an import)."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (
            node.level or (node.module or "").split(".")[0] == "fjr_mj"
        ):
            module = "." * node.level + (node.module or "")
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    found.append((node.lineno, f"from {module} import {alias.name}"))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            for line in node.value.splitlines():
                if not line.strip().startswith("from "):
                    continue
                try:
                    snippet = ast.parse(line.strip())
                except SyntaxError:
                    continue
                found += [(node.lineno, f"{t} (in a string)") for _, t in _private_imports(snippet)]
    return found


def test_no_module_imports_another_modules_private_names() -> None:
    """Package code uses only public names of other fjr_mj modules (``_x`` stays in its module;
    dunders such as ``__version__`` are fine). Tests may reach into internals; this checks the
    package: fjr_mj/ and controllers/ (fjr_mj.controllers)."""
    files = sorted((ROOT / "fjr_mj").rglob("*.py")) + sorted((ROOT / "controllers").glob("*.py"))
    assert len(files) > 30  # the walk found the package
    bad = [
        f"{path.relative_to(ROOT)}:{line}: {text}"
        for path in files
        for line, text in _private_imports(ast.parse(path.read_text(encoding="utf-8")))
    ]
    assert bad == [], "make these public names of their home module:\n" + "\n".join(bad)


def test_no_generic_top_level_controllers_package() -> None:
    # run outside the repo so the working directory cannot shadow site-packages
    assert _run("import importlib.util; print(importlib.util.find_spec('controllers'))") == "None"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> zipfile.ZipFile:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(out),
            str(ROOT),
        ],
        check=True,
        capture_output=True,
        cwd=out,
    )
    (whl,) = out.glob("fjr_mj-*.whl")
    return zipfile.ZipFile(whl)


def test_wheel_ships_models_scenarios_and_controllers(wheel: zipfile.ZipFile) -> None:
    names = set(wheel.namelist())
    for xml in (ROOT / "models").glob("*.xml"):
        assert f"fjr_mj/models/{xml.name}" in names
    for yml in (ROOT / "scenarios").rglob("*.yaml"):
        assert f"fjr_mj/scenarios/{yml.relative_to(ROOT / 'scenarios').as_posix()}" in names
    for py in (ROOT / "controllers").glob("*.py"):
        assert f"fjr_mj/controllers/{py.name}" in names
    # the friction plugin is built at install time and ships inside the package
    assert any(n.startswith("fjr_mj/_feeny_moon") and n.endswith((".so", ".pyd")) for n in names)
    tops = {n.split("/")[0] for n in names}
    assert tops == {"fjr_mj", next(t for t in tops if t.endswith(".dist-info"))}


def test_the_workflow_is_exported_from_the_package() -> None:
    import fjr_mj

    for name in (
        "load_scenario",
        "run_scenario",
        "simulate",
        "build_controller",
        "preset",
        "PRESETS",
        "build_model",
        "build_spec",
        "StepReference",
        "BatchSimulator",
    ):
        assert name in fjr_mj.__all__, name
        assert getattr(fjr_mj, name) is not None
    # every exported name resolves (a typo in the lazy table would only fail on use)
    for name in fjr_mj.__all__:
        getattr(fjr_mj, name)


def test_python_dash_m_runs_the_cli() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "fjr_mj", "--version"], capture_output=True, text=True, cwd="/"
    )
    assert out.returncode == 0 and out.stdout.startswith("fjr-mj ")


def _static_import_roots() -> list[Path]:
    """Where a static type checker looks for installed packages: each site-packages folder and
    the folders its ``.pth`` files name (their ``import`` lines are code, which checkers skip)."""
    import site

    roots: list[Path] = []
    for sp in [*site.getsitepackages(), site.getusersitepackages()]:
        sp_path = Path(sp)
        if not sp_path.is_dir():
            continue
        roots.append(sp_path)
        for pth in sorted(sp_path.glob("*.pth")):
            for line in pth.read_text(encoding="utf-8").splitlines():
                line = line.strip()
                if line and not line.startswith(("#", "import ", "import\t")):
                    roots.append((sp_path / line).resolve())
    return roots


def test_type_checkers_find_the_installed_package() -> None:
    # mypy and pyright do not run setuptools' editable import hook: the controllers must be on a
    # static path (the editable install is a link tree, setup.py; a plain install copies them)
    roots = _static_import_roots()
    found = [r for r in roots if (r / "fjr_mj" / "controllers" / "pd.py").is_file()]
    assert found, "no static path holds fjr_mj/controllers: type checkers cannot see them"
    assert (found[0] / "fjr_mj" / "__init__.py").is_file()


@pytest.mark.slow
def test_mypy_resolves_the_public_names(tmp_path: Path) -> None:
    # a user's script outside the checkout, as a user would type-check it; the deliberate
    # wrong assignment proves mypy saw the real class (an unresolved import would be Any)
    import mypy.api as mypy  # a dev dependency: absent, the test fails rather than skips

    snippet = tmp_path / "user.py"
    snippet.write_text(
        "from fjr_mj.controllers.pd import PDController\n"
        "from fjr_mj import load_scenario\n"
        "wrong: int = PDController\n",
        encoding="utf-8",
    )
    out, err, _rc = mypy.run(
        ["--follow-imports=silent", "--no-incremental", "--cache-dir=/dev/null", str(snippet)]
    )
    assert "import-not-found" not in out and "import-untyped" not in out, out
    assert 'expression has type "type[PDController]"' in out, out


def test_a_source_checkout_first_on_sys_path_still_finds_the_mapped_subpackages() -> None:
    # `python -m pytest` from the checkout's root puts the root first on sys.path: Python then
    # finds fjr_mj/ there, which has no controllers/ (pyproject maps it from the top level)
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import fjr_mj, fjr_mj.controllers.pd, "
        "fjr_mj.models, fjr_mj.scenarios; print(fjr_mj.__file__); "
        "print(fjr_mj.controllers.pd.__file__)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(ROOT)], capture_output=True, text=True, cwd="/"
    )
    assert out.returncode == 0, out.stderr
    pkg, pd = out.stdout.split()
    assert Path(pkg).resolve() == ROOT / "fjr_mj" / "__init__.py"
    assert Path(pd).resolve() == ROOT / "controllers" / "pd.py"
