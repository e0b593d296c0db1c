"""The README's Python example runs as written."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_examples() -> list[str]:
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## From Python") :]
    section = section[: section.index("\n## ", 3)]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def _python_example() -> str:
    return _python_examples()[0]


def test_every_python_block_of_from_python_runs(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    blocks = _python_examples()
    assert len(blocks) >= 2
    for code in blocks[1:]:  # the first is the test below
        exec(compile(code, "README.md", "exec"), {})


def test_the_python_example_runs_as_written(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # it writes runs/from_python under the working directory
    scope: dict = {}
    exec(compile(_python_example(), "README.md", "exec"), scope)
    records, res, results = scope["records"], scope["res"], scope["results"]
    assert [r.status for r in records] == ["completed", "completed"]
    assert (tmp_path / "runs" / "from_python" / "summary.json").is_file()
    assert res.status.value == "completed"
    assert [r.status.value for r in results] == ["completed"] * 3
