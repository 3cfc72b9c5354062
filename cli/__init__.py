"""The ``i2snake`` command line (installed as ``i2snake.cli``).

A thin click tree over the library: commands parse options, call the library and turn an
:class:`~i2snake.errors.I2SnakeError` into a one-line message and exit code 1.  Each command
group lives in its own module and is registered at the bottom of this file with one line.
"""

from __future__ import annotations

import logging
import sys

import click

from i2snake import __version__


@click.group(
    context_settings={"help_option_names": ["-h", "--help"], "auto_envvar_prefix": "I2SNAKE"}
)
@click.version_option(__version__, prog_name="i2snake")
@click.option("-v", "--verbose", count=True, help="More log output on stderr (-v info, -vv debug).")
def main(verbose: int) -> None:
    """Simulator and control stack of the i²Snake robotic platform for endoscopic ENT surgery.

    A 7-DOF tendon-driven snake endoscope with a camera and two 5-DOF instruments, carried by a
    KUKA LBR iiwa 14 and teleoperated from an EM-tracked master and three foot pedals.
    Every command prints a table for people; --json prints JSON alone on stdout for programs.
    """
    from i2snake.runtime.clock import CLEAN_STOPS

    # a headless run started from here ends cleanly on Ctrl-C/SIGTERM (summary, recording)
    CLEAN_STOPS[0] = True
    click.get_current_context().call_on_close(lambda: CLEAN_STOPS.__setitem__(0, False))
    level = logging.WARNING - 10 * min(verbose, 2)
    logging.basicConfig(
        level=level, stream=sys.stderr, format="%(levelname)s %(name)s: %(message)s"
    )


def _register() -> None:
    from i2snake.cli import bench, calibrate_cmds, hw_cmds, model_cmds, sim_cmds, teleop_cmds

    main.add_command(model_cmds.info)
    main.add_command(model_cmds.fk)
    main.add_command(model_cmds.export_urdf)
    main.add_command(model_cmds.tendons)
    main.add_command(sim_cmds.scene)
    main.add_command(sim_cmds.sim)
    main.add_command(bench.bench)
    main.add_command(calibrate_cmds.calibrate)
    main.add_command(teleop_cmds.teleop)
    main.add_command(teleop_cmds.simulate)
    main.add_command(teleop_cmds.replay)
    main.add_command(teleop_cmds.plot)
    bench.bench.add_command(sim_cmds.bench_sim, name="sim")
    bench.bench.add_command(sim_cmds.bench_contact, name="contact")
    main.add_command(hw_cmds.hw)


_register()
