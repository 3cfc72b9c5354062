"""PNG plots of the calibration fits (``i2snake calibrate … --plot DIR``).

A face, not the core: matplotlib is imported inside the functions (the Agg canvas, no pyplot
and no global state), so importing this module costs nothing and works without a display.
Each function writes one PNG and returns its path.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from i2snake.calibration.procedures import (
        FTResult,
        HomingResult,
        MasterResult,
        PayloadResult,
        TendonResult,
    )


def _figure(rows: int, cols: int, size: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path


def plot_tendon_fits(result: TendonResult, path: str | Path) -> Path:
    """One panel per DOF: measured angle minus the fitted line (g·u + c) against the command
    u, with the fitted deadband model: the loop's height is g·b."""
    n = len(result.fits)
    cols = min(4, n)
    rows = math.ceil(n / cols)
    fig, axes = _figure(rows, cols, (3.2 * cols, 2.8 * rows))
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, f in zip(axes.flat, result.fits, strict=False):
        # the deviation from the fitted straight line shows the deadband loop (height g·b)
        lin = f.gain * f.u + f.offset
        ax.plot(f.u, (f.theta - lin) * 1e3, ".", ms=3, color="0.5", label="measured")
        ax.plot(f.u, (f.fitted - lin) * 1e3, "-", lw=1, color="C0", label="model")
        ax.set_title(
            f"{f.name}: b = {f.backlash * 1e3:.1f} ± {f.backlash_std * 1e3:.1f} mrad\n"
            f"g = {f.gain:.4f} ± {f.gain_std:.4f}",
            fontsize=8,
        )
        ax.set_xlabel("command [rad]", fontsize=8)
        ax.set_ylabel("θ − g·u − c [mrad]", fontsize=8)
        ax.tick_params(labelsize=7)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle("tendon deadband and gain", fontsize=10)
    return _save(fig, path)


def plot_ft(result: FTResult, path: str | Path) -> Path:
    """Bias per axis with its uncertainty; with a load check, measured against applied."""
    from i2snake.calibration.ft import AXES

    cols = 2 if result.check is not None else 1
    fig, axes = _figure(1, cols, (5.0 * cols, 3.5))
    ax = axes[0, 0]
    x = np.arange(6)
    ax.bar(x, result.bias, yerr=result.rest.noise_std, color="C0", capsize=3)
    ax.set_xticks(x, AXES)
    ax.set_title("bias (error bars: sample noise σ)", fontsize=9)
    ax.set_ylabel("N, N·m")
    if result.check is not None and result.applied is not None and result.measured is not None:
        ax = axes[0, 1]
        for i, name in enumerate(AXES):
            sel = np.abs(result.applied[:, i]) > 0
            ax.plot(result.applied[sel, i], result.measured[sel, i], "o", ms=4, label=name)
        lim = float(np.abs(result.applied).max()) * 1.1
        ax.plot([-lim, lim], [-lim, lim], "k--", lw=0.8)
        ax.set_title(
            f"known loads: max cross-talk {result.check.max_crosstalk * 100:.2f} % FS",
            fontsize=9,
        )
        ax.set_xlabel("applied")
        ax.set_ylabel("measured")
        ax.legend(fontsize=7)
    return _save(fig, path)


def plot_payload(result: PayloadResult, path: str | Path) -> Path:
    """Measured force and torque at each pose against the fitted weight's (+ bias): the
    points on the diagonal are what the fit explains; the gravity directions on a sphere."""
    from i2snake.calibration.payload import gravity_wrench

    f = result.fit
    g = result.gravity_in_sensor  # (K × 3), sensor frame
    model = np.array([gravity_wrench(np.eye(3), f.mass, f.com, gk) + f.bias for gk in g])
    fig, axes = _figure(1, 2, (10.0, 3.8))
    for j, (lo, unit, what) in enumerate(((0, "N", "force"), (3, "N·m", "torque"))):
        ax = axes[0, j]
        for i, name in enumerate(("x", "y", "z")):
            ax.plot(model[:, lo + i], result.measured[:, lo + i], "o", ms=5, label=f"{what} {name}")
        lim = float(np.abs(np.r_[model[:, lo : lo + 3].ravel(), 1e-9]).max()) * 1.1
        ax.plot([-lim, lim], [-lim, lim], "k--", lw=0.8)
        ax.set_xlabel(f"fit: weight + bias [{unit}]")
        ax.set_ylabel(f"measured [{unit}]")
        rms = f.rms_residual[j]
        ax.set_title(f"{what} at {f.poses} poses: residual RMS {rms:.3g} {unit}", fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle(
        f"payload {f.mass:.5g} ± {f.mass_std:.2g} kg, centre of mass "
        f"({', '.join(f'{c * 1e3:.1f}' for c in f.com)}) mm in the sensor frame",
        fontsize=10,
    )
    return _save(fig, path)


def plot_master(result: MasterResult, path: str | Path) -> Path:
    """The guided motions in the monitor frame (x–y and x–z views) after registration."""
    T = result.registration.T_monitor_tracker
    fig, axes = _figure(1, 2, (9.0, 4.0))
    for name, P in result.motions.items():
        Q = P @ T[:3, :3].T + T[:3, 3]
        axes[0, 0].plot(Q[:, 0] * 1e3, Q[:, 1] * 1e3, ".", ms=2, label=name)
        axes[0, 1].plot(Q[:, 0] * 1e3, Q[:, 2] * 1e3, ".", ms=2, label=name)
    for ax, (a, b) in zip(axes[0], (("x", "y"), ("x", "z")), strict=True):
        ax.set_xlabel(f"monitor {a} [mm]")
        ax.set_ylabel(f"monitor {b} [mm]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7)
    r = result.registration
    fig.suptitle(
        f"master registration: {r.rms_m * 1e3:.2f} mm RMS, axes {math.degrees(r.max_rad):.2f}° max",
        fontsize=10,
    )
    return _save(fig, path)


def plot_homing(result: HomingResult, path: str | Path) -> Path:
    """Position and current of each homed axis, with the detected stall."""
    n = max(1, len(result.traces))
    fig, axes = _figure(n, 1, (6.0, 2.2 * n))
    for ax, (name, (t, x, cur)) in zip(axes[:, 0], result.traces.items(), strict=False):
        ax.plot(t, x, color="C0")
        ax.set_ylabel(f"{name} [rad]", fontsize=8)
        ax2 = ax.twinx()
        ax2.plot(t, cur, color="C1")
        ax2.set_ylabel("current [A]", fontsize=8)
        st = result.stalls[name]
        ax.axvline(st.t, color="k", ls="--", lw=0.8)
        ax.set_title(f"{name}: offset {result.offsets[name] * 1e3:.2f} mrad", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    return _save(fig, path)
