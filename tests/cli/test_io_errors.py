"""A path the user names that cannot be written is a one-line error, never a traceback."""

from __future__ import annotations

from click.testing import CliRunner
from i2snake.cli import main


def test_unwritable_output_paths_are_one_line(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    for args in (
        ["export-urdf", "--out", str(blocker / "sub")],
        ["bench", "admittance", "--plot", str(blocker / "plots")],
    ):
        res = CliRunner().invoke(main, args)
        assert res.exit_code == 1, args
        assert "Traceback" not in res.output
        assert res.output.startswith("Error: ") and res.output.count("\n") == 1, res.output
