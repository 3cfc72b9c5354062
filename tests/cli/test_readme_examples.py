"""The README's Python examples run as written (each block on its own), so the documented API
stays the real one."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"


def _python_blocks() -> list[str]:
    text = README.read_text(encoding="utf-8")
    section = text.split("### From Python", 1)[1].split("\n### ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def test_the_readme_has_its_python_examples():
    blocks = _python_blocks()
    assert len(blocks) == 3 and all("import" in b for b in blocks)


@pytest.mark.sim
@pytest.mark.parametrize("index", range(3))
def test_a_readme_example_runs_as_written(index, capsys):
    exec(compile(_python_blocks()[index], f"README.md example {index + 1}", "exec"), {})
    if index == 2:
        assert "the snake base moved" in capsys.readouterr().out
