"""The control core imports with PyBullet blocked (the pure-core rule)."""

from __future__ import annotations

import math
import re
import subprocess
import sys

import pytest

from i2snake.control import (
    AdmittanceParams,
    BaselineParams,
    DlsParams,
    DualStepParams,
    InstrumentIKParams,
    JlmParams,
)
from i2snake.errors import InvalidInput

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


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda: AdmittanceParams(damping=-8.0), "AdmittanceParams.damping: expected a number > 0"),
        (lambda: AdmittanceParams(mass=math.nan), "AdmittanceParams.mass: expected a finite"),
        (lambda: AdmittanceParams(dt=-1e-5), "AdmittanceParams.dt: expected a number > 0 s"),
        (lambda: DualStepParams(arm_iterations=0), "DualStepParams.arm_iterations: expected"),
        (lambda: DualStepParams(dt=-1e-3), "DualStepParams.dt: expected a number > 0 s"),
        (lambda: DlsParams(gain=2.0), "DlsParams.gain: expected a number <= 1"),
        (lambda: BaselineParams(dt=0.0), "BaselineParams.dt: expected a number > 0 s"),
        (lambda: JlmParams(h_min=1.0), "JlmParams.h_min: expected a number < 1"),
        (lambda: JlmParams(power=True), "JlmParams.power: expected a number, got True"),
        (lambda: JlmParams(power="4"), "JlmParams.power: expected a number, got '4'"),
        (lambda: AdmittanceParams(mass=10**400), "mass: expected a number kg, got an integer too"),
        (lambda: InstrumentIKParams(length_scale=-0.01), "InstrumentIKParams.length_scale: "),
        # a choice it does not have ran as the other one: 'Twist' made the pose error
        (lambda: DlsParams(error="Twist"), "DlsParams.error: expected one of 'pose', 'twist'"),
        (lambda: JlmParams(enabled="no"), "JlmParams.enabled: expected true or false, got 'no'"),
        (lambda: DualStepParams(arm_iterations=4.5), "arm_iterations: expected an integer"),
        (lambda: DualStepParams(arm={"mu0": 1.0}), "DualStepParams.arm: expected a DlsParams"),
        (lambda: BaselineParams(dls=None), "BaselineParams.dls: expected a DlsParams, got None"),
        # the cross-field check a file gets (it was only raised when the IK was made)
        (
            lambda: DualStepParams(virtual_joints=("insertoin",)),
            "DualStepParams.virtual_joints: unknown joint 'insertoin'",
        ),
    ],
)
def test_parameters_built_in_python_are_checked_as_a_files_are(make, words) -> None:
    # from a file the loader checked these; from Python a negative damping ran: a 1.5 N push
    # on AdmittanceParams(damping=-8) was at z = 97 km after 1 s
    with pytest.raises(InvalidInput, match=re.escape(words)):
        make()


def test_the_defaults_and_the_bounds_themselves_are_accepted() -> None:
    AdmittanceParams(coulomb=0.0, coulomb_torque=0.0)
    DualStepParams(arm_iterations=1, arm_tolerance=0.0, dt=None)
    DlsParams(gain=1.0, lambda_max=0.0)
    BaselineParams()
    JlmParams()
    InstrumentIKParams()
