"""The calibration core is pure: numpy + pinocchio, no clocks, sockets, threads, PyBullet or
plotting (only plots.py, a face, imports matplotlib, and lazily)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import i2snake.calibration

FORBIDDEN = {"pybullet", "pybullet_data", "socket", "threading", "time", "click", "matplotlib"}


def _imports(path):
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module


def test_calibration_core_imports_nothing_forbidden():
    root = Path(i2snake.calibration.__file__).parent
    bad = [
        f"{p.name}: {m}"
        for p in sorted(root.glob("*.py"))
        if p.name != "plots.py"
        for m in _imports(p)
        if m.split(".")[0] in FORBIDDEN
    ]
    assert bad == []


def test_calibration_imports_with_pybullet_and_matplotlib_blocked():
    code = (
        "import sys\n"
        "for m in ('pybullet', 'pybullet_data', 'matplotlib', 'click'):\n"
        "    sys.modules[m] = None\n"
        "import i2snake.calibration.procedures, i2snake.calibration.files, i2snake.calibration.plots\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
