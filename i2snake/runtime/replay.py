"""Re-run a recording in simulation and measure how far the new run is from the recorded one."""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from i2snake.config.schema import from_dict, to_dict
from i2snake.recording.mcap_log import RecordingError, read_recording
from i2snake.teleop.config import Scenario
from i2snake.teleop.scripts import MasterScript, WrenchScript


def replay_recording(path: str | Path) -> dict:
    """Re-run ``path`` (recorded by ``i2snake teleop/simulate --record``) and compare tips.

    Returns:
        ``{"recording", "backend", "samples", "tip_deviation_max_m",
        "tip_deviation_mean_m", "truncated", "losses", "samples_lost", "summary"}``, and
        ``"note"`` when the recording was made on another backend than the simulator
        (``backend``: the recorded one) or lost stretches to damage.  ``losses``: each
        stretch the recording lost (``t_start``, ``t_end`` [s], ``exact``, ``why``);
        ``samples_lost``: the re-run's tip samples in them, which are not compared (the
        deviations are over the intact spans only).
    """
    from i2snake.runtime.robot_session import ROBOT_BACKEND
    from i2snake.runtime.session import run_scenario

    rec = read_recording(path)
    meta = rec.metadata
    # teleop with a live master, in the GUI or on the robot records no script: nothing to re-run
    robot = meta.get("backend") == ROBOT_BACKEND
    if "live_master" in meta or meta.get("gui") or robot:
        if robot:
            source = f"the robot ({meta.get('hardware_file', 'its hardware file')})"
        elif "live_master" in meta:
            source = f"a live master ({meta['live_master']})"
        else:
            source = "the GUI's keyboard master (teleop --gui)"
        raise RecordingError(
            f"{path}: recorded from {source}: only scripted runs (i2snake simulate, teleop "
            "--headless on a script) can be replayed; plot it with i2snake plot"
        )
    for key in ("scenario", "master_csv"):
        if key not in meta:
            why = f"it is damaged: {rec.reason}" if rec.losses else "not recorded by i2snake?"
            raise RecordingError(f"{path}: no {key!r} in the recording's metadata ({why})")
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
    duration = scenario.duration
    if rec.truncated or old[-1].t < scenario.duration - 0.02:  # cut off, or stopped early (a
        duration = old[-1].t + 1e-3  # signal): re-run as far as it went, not the whole script
    scene, platform = _recorded_scene(path, meta)
    notes = []
    if scene is not None:
        changed = _changed_since(scenario, scene, platform)
        if changed:
            notes.append(
                f"the scene or platform file has changed since the recording ({changed}): the "
                "replay uses the recording's own copy"
            )
    if Path(meta.get("scenario_file") or "").is_absolute():  # (older recordings: relative
        notes += _inputs_changed(scenario, meta)  # to a working folder that is not known)
    with tempfile.TemporaryDirectory() as tmp:
        calibration = None  # a recording without the key: the scenario's file, as it is now
        if isinstance(meta.get("calibration_yaml"), str):
            calibration = ""
            if meta["calibration_yaml"]:
                calibration = Path(tmp) / "calibration.yaml"  # the recording's own copy
                calibration.write_text(meta["calibration_yaml"], encoding="utf-8")
        new_path = Path(tmp) / "replay.mcap"
        summary, _ = run_scenario(
            scenario,
            record=new_path,
            master=master,
            wrench=wrench,
            duration=duration,
            calibration=calibration,
            scene=scene,
            platform=platform,
        )
        if summary.fault:  # stopped (Ctrl-C/SIGTERM) or faulted: the comparison is not whole
            raise RecordingError(f"{path}: the re-run did not finish ({summary.fault})")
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
    # a hole in the recording: its samples are not compared, and the report says how many
    recorded = {round(m.t, 6) for m in old}
    lost = [t for t in new if t not in recorded and any(_within(t, x) for x in rec.losses)]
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
        "losses": [
            {"t_start": x.t_start, "t_end": x.t_end, "exact": x.exact, "why": x.why}
            for x in rec.losses
        ],
        "samples_lost": len(lost),
        "summary": summary.contract(),
    }
    if rec.losses:
        notes.append(
            f"the recording lost {', '.join(x.span() for x in rec.losses)} to damage: the "
            f"re-run's {len(lost)} tip samples there are not compared (the deviations are "
            "over the intact spans only)"
        )
    if backend != "sim":
        notes.append(
            f"recorded on the {backend} backend but re-run in the simulator: the deviations "
            "include the difference between the two (timing, arm period, device models), "
            "not only the controller's"
        )
    if notes:
        report["note"] = "; ".join(notes)
    return report


def _within(t: float, loss: Any) -> bool:
    """Log time ``t`` [s] is in the time range of ``loss`` (its own range, closed; or the
    bounds around it, open; ``None``: unbounded on that side)."""
    eps = 1e-9
    a = -np.inf if loss.t_start is None else loss.t_start
    b = np.inf if loss.t_end is None else loss.t_end
    return a - eps <= t <= b + eps if loss.exact else a < t < b


def _recorded_scene(path: str | Path, meta: dict) -> tuple[Any, Any]:
    """The scene (the scenario's overrides applied) and the platform the recording ran on, as
    it stored them — ``(None, None)`` for a recording without them (older files)."""
    from i2snake.config.platform import platform_from_dict
    from i2snake.config.scene import Scene

    sd, pd = meta.get("scene"), meta.get("platform")
    if not isinstance(sd, dict) or not isinstance(pd, dict):
        return None, None
    internal = {f.name for f in dataclasses.fields(Scene) if f.metadata.get("internal")}
    data = {k: v for k, v in sd.items() if k not in internal}
    data["platform"] = ""  # the recorded platform below, not the file it was read from
    where = f"{path} (the recorded scene)"
    scene = dataclasses.replace(
        from_dict(Scene, data, source=where), name=str(sd.get("name", "")), source=where
    )
    platform = platform_from_dict(
        {k: v for k, v in pd.items() if k != "source"}, source=f"{path} (the recorded platform)"
    )
    return scene, platform


def _inputs_changed(scenario: Scenario, meta: dict) -> list[str]:
    """A note for each of the run's scripts (master, wrench) that has changed on disk since
    the recording, or is gone: the replay uses the recording's copies either way.  (The
    calibration is not compared: a run's ``--calibration`` may have replaced the scenario's.)"""
    out = []
    for what, rel, key in (
        ("master script", scenario.master, "master_csv"),
        ("wrench script", scenario.wrench, "wrench_csv"),
    ):
        copy = meta.get(key)
        if not rel or not isinstance(copy, str):
            continue
        p = scenario.path_of(rel)
        try:
            now = p.read_text(encoding="utf-8-sig")
        except FileNotFoundError:
            out.append(f"the {what} {p} is gone: the replay uses the recording's copy")
            continue
        except (OSError, UnicodeDecodeError):
            continue  # (unreadable now: the copy is what counts)
        if now.replace("\r\n", "\n") != copy.replace("\r\n", "\n"):
            out.append(
                f"the {what} {p} has changed since the recording: the replay uses the "
                "recording's copy"
            )
    return out


def _changed_since(scenario: Scenario, scene: Any, platform: Any) -> str:
    """Which top-level sections of the scene (or the platform) on disk now differ from the
    recorded ones ("" if none, or if the files no longer load)."""
    from i2snake.errors import I2SnakeError
    from i2snake.runtime.session import scene_for

    try:
        now = scene_for(scenario)
        now_platform = now.load_platform()
    except I2SnakeError:
        return ""
    a, b = to_dict(now), to_dict(scene)
    keys = [k for k in a if k not in ("name", "source", "platform") and a[k] != b.get(k)]
    if to_dict(now_platform) | {"source": ""} != to_dict(platform) | {"source": ""}:
        keys.append("platform")
    return ", ".join(keys)
