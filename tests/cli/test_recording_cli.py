"""A command that reads a damaged recording says in one line on stderr what it lost, and
works on the rest."""

from __future__ import annotations

import io
import subprocess
import sys

import numpy as np

from i2snake.recording.mcap_log import Recorder, read_recording


def _damaged(tmp_path):
    """A recording whose fourth chunk (t=0.2-0.3 s) has a flipped byte in its records."""
    from mcap.reader import make_reader

    path = tmp_path / "run.mcap"
    with Recorder(path, flush_period=0.1) as rec:
        for i in range(500):
            t = i * 0.001
            rec.write("/tip", t, {"actual_m": [t, 0, 0], "desired_m": None, "rcm_error_m": 0.0})
            if i % 10 == 0:
                rec.write("/mode", t, {"mode": "none"})
    data = bytearray(path.read_bytes())
    summary = make_reader(io.BytesIO(bytes(data))).get_summary()
    ci = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)[3]
    data[ci.chunk_start_offset + 53 + ci.compressed_size // 2] ^= 0x01  # in the zstd frame
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    return bad, ci


def test_plot_warns_of_the_lost_time_range_in_one_line_and_plots_the_rest(tmp_path):
    bad, ci = _damaged(tmp_path)
    r = read_recording(bad)
    (loss,) = r.losses
    assert (loss.t_start, loss.t_end) == (ci.message_start_time * 1e-9, ci.message_end_time * 1e-9)
    cli = [sys.executable, "-c", "from i2snake.cli import main; main()"]
    out = subprocess.run(
        [*cli, "plot", str(bad), "--out", str(tmp_path / "plots")],
        capture_output=True,
        text=True,
        check=False,
        cwd=tmp_path,  # (not a checkout: its i2snake/ would shadow the installed package)
    )
    assert out.returncode == 0, out.stderr
    (warning,) = [line for line in out.stderr.splitlines() if "WARNING" in line]
    assert f"{bad}: recording is corrupt: lost {r.lost_messages} of 550 messages, " in warning
    assert f"messages, t={loss.t_start:.3f}–{loss.t_end:.3f} s (" in warning
    names = [p.rsplit("/", 1)[1] for p in out.stdout.split()]
    assert names == ["tip.png", "rcm_error.png", "forces.png", "modes.png"]


def test_the_plot_draws_no_line_across_a_lost_span(tmp_path):
    from i2snake.recording.plots import _broken, _lost_spans

    bad, _ = _damaged(tmp_path)
    r = read_recording(bad)
    (span,) = _lost_spans(r)
    t = np.array([m.t for m in r.topic("/tip")])
    bt, by = _broken(t, t * 2, [span])
    (gap,) = np.flatnonzero(np.isnan(bt))
    assert bt[gap - 1] <= span[0] < span[1] <= bt[gap + 1] and np.isnan(by[gap])
    assert np.array_equal(np.delete(bt, gap), t)
