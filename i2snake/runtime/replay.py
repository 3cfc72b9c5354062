"""Re-run a recording in simulation and measure how far the new run is from the recorded one."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from i2snake.config.schema import from_dict
from i2snake.recording.mcap_log import RecordingError, read_recording
from i2snake.teleop.config import Scenario
from i2snake.teleop.scripts import MasterScript, WrenchScript


def replay_recording(path: str | Path) -> dict:
    """Re-run ``path`` (recorded by ``i2snake teleop/simulate --record``) and compare tips.

    Returns:
        ``{"recording", "backend", "samples", "tip_deviation_max_m",
        "tip_deviation_mean_m", "truncated", "summary"}``, and ``"note"`` when the recording
        was made on another backend than the simulator (``backend``: the recorded one).
    """
    from i2snake.runtime.session import run_scenario

    rec = read_recording(path)
    meta = rec.metadata
    # teleop with a live master or in the GUI records no script: there is nothing to re-run
    if "live_master" in meta or meta.get("gui"):
        source = (
            f"a live master ({meta['live_master']})"
            if "live_master" in meta
            else "the GUI's keyboard master (teleop --gui)"
        )
        raise RecordingError(
            f"{path}: recorded from {source}: only scripted runs (i2snake simulate, teleop "
            "--headless on a script) can be replayed; plot it with i2snake plot"
        )
    for key in ("scenario", "master_csv"):
        if key not in meta:
            raise RecordingError(
                f"{path}: no {key!r} in the recording's metadata (not recorded by i2snake?)"
            )
    if not isinstance(meta["scenario"], dict):
        raise RecordingError(
            f"{path}: metadata 'scenario' is not a mapping (got {type(meta['scenario']).__name__})"
        )
    text_keys = (
        ("master_csv", True),
        ("wrench_csv", False),
        ("scenario_file", False),
        ("backend", False),
    )
    for key, required in text_keys:
        value = meta.get(key)
        if not (isinstance(value, str) or (value is None and not required)):
            raise RecordingError(
                f"{path}: metadata {key!r} is not text (got {type(value).__name__})"
            )
    data = dict(meta["scenario"])
    data.pop("source", None)
    scenario = from_dict(Scenario, data, source=f"{path} (metadata)")
    src = meta.get("scenario_file") or str(path)
    scenario = Scenario(**{**scenario.__dict__, "source": src})
    master = MasterScript.load(f"{path}:master_csv", meta["master_csv"])
    wrench = (
        WrenchScript.load(f"{path}:wrench_csv", meta["wrench_csv"])
        if meta.get("wrench_csv")
        else None
    )
    old = rec.topic("/tip")
    if not old:
        raise RecordingError(f"{path}: holds no /tip messages to compare with")
    old_tip = rec.field("/tip", "actual_m", 3)  # checked before the (long) re-run
    duration = old[-1].t + 1e-3 if rec.truncated else scenario.duration
    with tempfile.TemporaryDirectory() as tmp:
        new_path = Path(tmp) / "replay.mcap"
        summary, _ = run_scenario(
            scenario, record=new_path, master=master, wrench=wrench, duration=duration
        )
        rerun = read_recording(new_path)
        new = {
            round(m.t, 6): p
            for m, p in zip(rerun.topic("/tip"), rerun.field("/tip", "actual_m", 3), strict=True)
        }
    dev = []
    for m, p_old in zip(old, old_tip, strict=True):
        p_new = new.get(round(m.t, 6))
        if p_new is not None:
            dev.append(float(np.linalg.norm(p_old - p_new)))
    if not dev:
        raise RecordingError(f"{path}: no common time stamps between the recording and the re-run")
    # the re-run is always in the simulator; a run on another backend (e.g. the emulated
    # devices, with their own arm period) differs from it by more than the controller does
    backend = meta.get("backend") or "sim"
    report = {
        "recording": str(path),
        "backend": backend,
        "samples": len(dev),
        "tip_deviation_max_m": max(dev),
        "tip_deviation_mean_m": float(np.mean(dev)),
        "truncated": rec.truncated,
        "summary": summary.contract(),
    }
    if backend != "sim":
        report["note"] = (
            f"recorded on the {backend} backend but re-run in the simulator: the deviations "
            "include the difference between the two (timing, arm period, device models), "
            "not only the controller's"
        )
    return report
