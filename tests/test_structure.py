"""The package's shape, read from its source (``ast``, nothing imported): no import cycle in
``fjr_mj/`` and ``controllers/`` (imports inside functions counted), no function over 80 lines
(the batch hot loop: 120), no block nested deeper than 4 in a function, no module over 900
lines.

Code that broke a limit before these tests existed is listed in :data:`ALLOWED`, each entry
with the size it had; an entry must not grow, and one that no longer breaks its limit fails
the test until it is removed, so the list only shrinks.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: source folder -> the package it installs as (pyproject's package-dir)
PACKAGES = {"fjr_mj": "fjr_mj", "controllers": "fjr_mj.controllers"}

MAX_FUNCTION_LINES = 80
#: the batch hot loop and its limit
HOT_LOOP = ("fjr_mj.simulator", "BatchSimulator.run")
MAX_HOT_LOOP_LINES = 120
MAX_NESTING = 4
MAX_MODULE_LINES = 900

#: Offenders that predate these tests, with their size then (main at 8719284; lines, or nesting
#: depth). Other work is splitting these modules; remove an entry when its code meets the limit.
ALLOWED: dict[tuple[str, str, str], int] = {
    # (module, "module" | "lines" | "nesting", function): its size then
    ("fjr_mj.cli", "lines", "build_parser"): 169,
    ("fjr_mj.controllers.fl_hinf", "lines", "FLHinfController._design"): 86,
    ("fjr_mj.controllers.riccati", "lines", "hinf_care"): 113,
    ("fjr_mj.controllers.uncertainty", "lines", "parse_uncertain"): 108,
    ("fjr_mj.linear", "lines", "closed_loop_statespace"): 83,
    ("fjr_mj.linear", "lines", "measure_frequency_response"): 103,
    ("fjr_mj.recording", "lines", "log_run"): 120,
    ("fjr_mj.report", "module", ""): 1214,
    ("fjr_mj.report", "nesting", "sweep_figure"): 5,
    ("fjr_mj.reproduce", "lines", "reproduce"): 114,
    ("fjr_mj.reproduce", "lines", "write_markdown"): 183,
    ("fjr_mj.reproduce", "module", ""): 2122,
    ("fjr_mj.reproduce", "nesting", "quick_scenario"): 5,
    ("fjr_mj.simulator", "lines", "BatchSimulator.run"): 242,
    ("fjr_mj.simulator", "nesting", "BatchSimulator.run"): 6,
    ("fjr_mj.studies", "lines", "gamma_study"): 126,
    ("fjr_mj.sweep", "lines", "run_sweep"): 131,
    ("fjr_mj.sweep", "module", ""): 1286,
    ("fjr_mj.sweep", "nesting", "_on_executor"): 5,
    ("fjr_mj.sweep", "nesting", "run_sweep"): 6,
}

#: Import edges that close a cycle and predate this test in main (efb672e), each inside a
#: function: fjr_mj.resume's journal rebuilder imports the sweep and the scenario package,
#: which import resume (the sweep directly, the scenario package through outdir's path
#: limits); report_mc imports report's helpers and report imports report_mc. Their owners
#: break them; remove an edge when it is gone.
ALLOWED_CYCLE_EDGES = {
    ("fjr_mj.resume", "fjr_mj.sweep"),
    ("fjr_mj.resume", "fjr_mj.scenario"),
    ("fjr_mj.report_mc", "fjr_mj.report"),
}

COMPOUND = (ast.If, ast.For, ast.AsyncFor, ast.While, ast.With, ast.AsyncWith, ast.Try, ast.Match)
if hasattr(ast, "TryStar"):
    COMPOUND = (*COMPOUND, ast.TryStar)


def _modules() -> dict[str, Path]:
    out = {}
    for folder, package in PACKAGES.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = list(path.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join([package, *parts])] = path
    return out


MODULES = _modules()
TREES = {name: ast.parse(path.read_text("utf-8"), str(path)) for name, path in MODULES.items()}


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _type_checking_only(tree: ast.AST) -> set[int]:
    """ids of the import nodes under ``if TYPE_CHECKING:`` (never executed)."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            out |= {id(n) for b in node.body for n in ast.walk(b)}
    return out


def _targets(name: str, node: ast.Import | ast.ImportFrom) -> set[str]:
    """The package modules an import statement in module ``name`` loads."""
    if isinstance(node, ast.Import):
        wanted = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:
            pkg = name if _is_package(name) else name.rsplit(".", 1)[0]
            pkg = ".".join(pkg.split(".")[: len(pkg.split(".")) - node.level + 1])
            base = f"{pkg}.{base}" if base else pkg
        wanted = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
    out = set()
    for w in wanted:
        parts = w.split(".")
        for k in range(1, len(parts) + 1):  # a module's import runs its packages' too
            m = ".".join(parts[:k])
            inside = name == m or name.startswith(m + ".")  # already being imported
            if m in MODULES and m != name and not inside:
                out.add(m)
    return out


def import_graph() -> dict[str, set[str]]:
    """module -> the package modules it imports, anywhere in it (functions included)."""
    graph: dict[str, set[str]] = {}
    for name, tree in TREES.items():
        skip = _type_checking_only(tree)
        edges: set[str] = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)) and id(node) not in skip:
                edges |= _targets(name, node)
        graph[name] = edges
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle, as the modules along it (first repeated at the end), or None."""
    state: dict[str, int] = {}  # 1: on the path, 2: done
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for t in sorted(graph.get(m, ())):
            if state.get(t) == 1:
                return path[path.index(t) :] + [t]
            if t not in state and (found := visit(t)) is not None:
                return found
        path.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)) is not None:
            return found
    return None


def _depth(body: list[ast.stmt]) -> int:
    """How deep compound statements nest in ``body`` (an ``elif`` is not a level; nested
    functions and classes are measured on their own)."""
    deepest = 0
    for node in body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            continue
        if not isinstance(node, COMPOUND):
            continue
        inner = []
        if isinstance(node, ast.If):
            inner.append(_depth(node.body))
            orelse = node.orelse
            if len(orelse) == 1 and isinstance(orelse[0], ast.If):  # elif
                inner.append(_depth(orelse) - 1)
            else:
                inner.append(_depth(orelse))
        elif isinstance(node, ast.Match):
            inner += [_depth(c.body) for c in node.cases]
        else:
            for field in ("body", "orelse", "finalbody"):
                inner.append(_depth(getattr(node, field, []) or []))
            inner += [_depth(h.body) for h in getattr(node, "handlers", [])]
        deepest = max(deepest, 1 + max(inner, default=0))
    return deepest


def _functions(tree: ast.Module) -> list[tuple[str, ast.FunctionDef | ast.AsyncFunctionDef]]:
    out = []

    def walk(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out.append((prefix + child.name, child))
                walk(child, f"{prefix}{child.name}.")
            elif isinstance(child, ast.ClassDef):
                walk(child, f"{prefix}{child.name}.")
            else:
                walk(child, prefix)

    walk(tree, "")
    return out


def measurements() -> dict[tuple[str, str, str], tuple[int, int]]:
    """Every size over its limit: (module, kind, function) -> (size, limit)."""
    out = {}
    for name, tree in TREES.items():
        lines = len(MODULES[name].read_text("utf-8").splitlines())
        if lines > MAX_MODULE_LINES:
            out[name, "module", ""] = (lines, MAX_MODULE_LINES)
        for qual, fn in _functions(tree):
            n = fn.end_lineno - fn.lineno + 1  # type: ignore[operator]
            limit = MAX_HOT_LOOP_LINES if (name, qual) == HOT_LOOP else MAX_FUNCTION_LINES
            if n > limit:
                out[name, "lines", qual] = (n, limit)
            depth = _depth(fn.body)
            if depth > MAX_NESTING:
                out[name, "nesting", qual] = (depth, MAX_NESTING)
    return out


def test_the_import_graph_has_no_cycle():
    graph = import_graph()
    assert graph["fjr_mj.scenario.expand"], "the walker sees imports"  # sanity
    for a, b in ALLOWED_CYCLE_EDGES:
        assert b in graph[a], f"{a} no longer imports {b}: remove it from ALLOWED_CYCLE_EDGES"
        graph[a] = graph[a] - {b}
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])
    for a, b in ALLOWED_CYCLE_EDGES:  # each allowed edge still closes a cycle
        graph[a] = graph[a] | {b}
        assert find_cycle(graph) is not None, f"{a} -> {b} closes no cycle now: remove it"
        graph[a] = graph[a] - {b}


def test_the_cycle_finder_finds_a_cycle_through_a_function_import():
    # a -> b at the top, b -> a inside a function: a cycle (it runs when b's function does)
    tree = ast.parse("def f():\n    from fjr_mj.a import x\n")
    node = next(n for n in ast.walk(tree) if isinstance(n, ast.ImportFrom))
    assert node.module == "fjr_mj.a"
    assert find_cycle({"a": {"b"}, "b": {"a"}}) == ["a", "b", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_nesting_is_measured_as_blocks_inside_blocks():
    src = (
        "def f(x):\n"
        "    for i in x:\n"  # 1
        "        if i:\n"  # 2
        "            pass\n"
        "        elif i > 1:\n"  # still 2
        "            with x:\n"  # 3
        "                try:\n"  # 4
        "                    pass\n"
        "                except E:\n"
        "                    while x:\n"  # 5
        "                        pass\n"
        "    def g():\n"  # measured on its own
        "        pass\n"
    )
    (fn,) = [n for n in ast.parse(src).body if isinstance(n, ast.FunctionDef)]
    assert _depth(fn.body) == 5


def test_functions_and_modules_keep_their_limits():
    found = measurements()
    new = {k: v for k, v in found.items() if k not in ALLOWED}
    grown = {k: (v[0], ALLOWED[k]) for k, v in found.items() if k in ALLOWED and v[0] > ALLOWED[k]}
    fixed = sorted(k for k in ALLOWED if k not in found)
    msgs = [f"{m} {kind} {fn}: {n} > {lim}" for (m, kind, fn), (n, lim) in sorted(new.items())]
    msgs += [f"{m} {kind} {fn}: grew to {n} (allowed {a})" for (m, kind, fn), (n, a) in
             sorted(grown.items())]  # fmt: skip
    msgs += [f"{m} {kind} {fn}: within its limit now; remove it from ALLOWED" for m, kind, fn in
             fixed]  # fmt: skip
    assert not msgs, "\n".join(msgs)


@pytest.mark.parametrize("module", ["fjr_mj.workflow", "fjr_mj.calibration"])
def test_the_workflow_modules_exist(module):
    assert module in MODULES
