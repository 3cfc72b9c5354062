"""``--backend sim|real``, ``--emulate`` and ``--hardware`` of ``teleop`` and ``simulate``."""

from __future__ import annotations

import pytest
from click.testing import CliRunner
from i2snake.cli import main


@pytest.mark.parametrize("command", ["teleop", "simulate"])
def test_help_lists_the_backend_options(command):
    r = CliRunner().invoke(main, [command, "--help"])
    assert r.exit_code == 0
    for opt in ("--backend", "--emulate", "--hardware"):
        assert opt in r.output


def test_real_backend_has_no_gui_and_names_a_missing_hardware_file(tmp_path):
    r = CliRunner().invoke(main, ["teleop", "--backend", "real", "--emulate", "--gui"])
    assert r.exit_code != 0
    assert [ln for ln in r.output.splitlines() if ln.strip()] == [
        "Error: --backend real --emulate runs headless (no --gui)"
    ]
    missing = tmp_path / "nope.yaml"
    r = CliRunner().invoke(
        main,
        [
            "simulate",
            "global_positioning",
            "--backend",
            "real",
            "--emulate",
            "--hardware",
            str(missing),
        ],
    )
    assert r.exit_code != 0
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "nope.yaml" in lines[0], r.output
