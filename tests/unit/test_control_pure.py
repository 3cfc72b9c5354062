"""The control core imports with PyBullet blocked (the pure-core rule)."""

from __future__ import annotations

import subprocess
import sys

CODE = """
import builtins, sys
real = builtins.__import__
def guard(name, *a, **k):
    if name.split('.')[0] == 'pybullet':
        raise ImportError('blocked: ' + name)
    return real(name, *a, **k)
builtins.__import__ = guard
import i2snake.control, i2snake.control.benchmarks
assert 'pybullet' not in sys.modules
print('ok')
"""


def test_control_imports_with_pybullet_blocked() -> None:
    r = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "ok"
