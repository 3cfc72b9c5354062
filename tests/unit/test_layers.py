"""The pure core imports without PyBullet or click and uses no sockets, threads or clocks
(DESIGN.md, layers)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import i2snake

PURE_PACKAGES = ("config", "model", "control", "backends", "teleop", "calibration")
PURE_MODULES = ("errors.py", "resources.py", "testing.py")
FORBIDDEN = {
    "pybullet",
    "pybullet_data",
    "socket",
    "threading",
    "time",
    "click",
    "can",
    "canopen",
    "pyigtl",
}


def _pure_files():
    root = Path(i2snake.__file__).parent
    for pkg in PURE_PACKAGES:
        yield from sorted((root / pkg).glob("**/*.py"))
    for mod in PURE_MODULES:
        yield root / mod


def test_pure_core_files_import_nothing_forbidden():
    bad = []
    for path in _pure_files():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            bad += [f"{path.name}: {n}" for n in names if n.split(".")[0] in FORBIDDEN]
    assert bad == []


def test_pure_core_imports_with_pybullet_blocked():
    mods = sorted(
        "i2snake." + ".".join(p.relative_to(Path(i2snake.__file__).parent).with_suffix("").parts)
        for p in _pure_files()
        if p.name != "__init__.py"
    )
    code = (
        "import sys\n"
        "for m in ('pybullet', 'pybullet_data', 'click', 'can', 'canopen'):\n"
        "    sys.modules[m] = None\n"
        + "".join(f"import {m}\n" for m in mods)
        + "print(len(sys.modules) > 0)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"
