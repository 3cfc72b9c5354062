"""Helpers shared by the CLI modules: error mapping, JSON output, tables."""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click
import numpy as np

from i2snake.errors import I2SnakeError

F = TypeVar("F", bound=Callable[..., Any])


class FiniteFloatRange(click.FloatRange):
    """``click.FloatRange`` that also refuses ``nan`` and ``inf`` (``float()`` parses both, and
    NaN passes every bound, being neither above nor below it)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None):
        v = super().convert(value, param, ctx)
        if not math.isfinite(v):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return v


def run_guarded(fn: F) -> F:
    """Decorator: an :class:`I2SnakeError` (or a file the user named that cannot be read or
    written) becomes a one-line ``click.ClickException``."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except I2SnakeError as exc:
            raise click.ClickException(str(exc)) from None
        except OSError as exc:  # a path the user gave cannot be read or written
            where = f"{exc.filename}: " if exc.filename else ""
            raise click.ClickException(f"{where}{exc.strerror or exc}") from None

    return wrapper  # type: ignore[return-value]


def check_writable(path: Path, option: str) -> None:
    """Refuse, before a long run, an output file that could not be written at its end: its
    folder (or the nearest existing one, for folders still to be made) must take a new file."""
    import os
    import tempfile

    parent = Path(path).parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{Path(path).name}.", suffix=".check", dir=parent)
    except OSError as exc:
        raise click.ClickException(
            f"{option} {path}: cannot write in {parent} ({exc.strerror or exc})"
        ) from None
    os.close(fd)
    os.unlink(tmp)


def make_plot_dir(plot_dir: Path | None) -> None:
    """Create ``--plot DIR`` before the work, not after it (a path that cannot be made fails in
    one line, at once, before a long run or a device moves)."""
    if plot_dir is None:
        return
    try:
        plot_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise click.ClickException(
            f"--plot {plot_dir}: cannot create it ({exc.strerror or exc})"
        ) from None
    check_writable(plot_dir / "plot.png", "--plot")


def check_recording(
    record: Path | None, overwrite: bool, *inputs: Path | None, ft_samples: bool = False
) -> None:
    """Refuse, before anything starts, a ``--record`` file that would destroy something: a
    file already there (a recording is never overwritten without ``--overwrite``), or one of
    the run's own ``inputs`` (never, even with ``--overwrite``); one that could not be
    written; and ``--ft-samples`` without a recording to hold them."""
    if record is None:
        if ft_samples:
            raise click.ClickException(
                "--ft-samples records the F/T stream: it goes with --record FILE"
            )
        return
    for path in inputs:
        if path is not None and Path(path).exists() and Path(path).resolve() == record.resolve():
            raise click.ClickException(f"--record {record}: that is one of this run's inputs")
    if record.is_dir():
        raise click.ClickException(f"--record {record}: is a directory; give a file name")
    if record.exists() and not overwrite:
        raise click.ClickException(
            f"--record {record}: already exists; a recording is not overwritten "
            "(give another name, or --overwrite to replace it)"
        )
    check_writable(record, "--record")


def _plain(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.floating | float):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def json_text(obj: Any, indent: int | None = None) -> str:
    """``obj`` as strict JSON (numpy arrays and floats made plain, NaN and ±inf null)."""
    return json.dumps(_plain(obj), indent=indent)


def echo_json(obj: Any) -> None:
    """Print ``obj`` as JSON alone on stdout (numpy arrays and floats made plain)."""
    click.echo(json_text(obj, indent=2))


def parse_floats(text: str, n: int | None, what: str) -> list[float]:
    """Parse ``"1,2,3"``; raise a ``click.BadParameter`` naming ``what`` on failure."""
    parts = text.split(",")
    if any(v.strip() == "" for v in parts):
        k = next(i for i, v in enumerate(parts) if v.strip() == "")
        raise click.BadParameter(
            f"value {k + 1} of {text!r} is empty (a missing value would shift the rest)",
            param_hint=what,
        )
    try:
        vals = [float(v) for v in parts]
    except ValueError:
        raise click.BadParameter(
            f"expected comma-separated numbers, got {text!r}", param_hint=what
        ) from None
    if n is not None and len(vals) != n:
        raise click.BadParameter(f"expected {n} values, got {len(vals)}", param_hint=what)
    if not all(math.isfinite(v) for v in vals):
        raise click.BadParameter("values must be finite", param_hint=what)
    return vals
