"""MCAP recordings: round trip, a torn file, and a writer killed mid-run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from i2snake.recording.mcap_log import Recorder, RecordingError, read_recording


def test_round_trip_with_metadata(tmp_path):
    path = tmp_path / "run.mcap"
    with Recorder(path, metadata={"platform": {"dof": 7}, "version": "0.1.0"}) as rec:
        for i in range(500):
            rec.write("/tip", i * 0.001, {"position_m": np.array([i, 0.5, np.nan]), "ok": True})
        rec.write("/events", 0.25, {"text": "teleop engaged"})
    r = read_recording(path)
    assert not r.truncated
    assert r.metadata == {"platform": {"dof": 7}, "version": "0.1.0"}
    tip = r.topic("/tip")
    assert len(tip) == 500 and tip[10].data["position_m"] == [10, 0.5, None]
    assert tip[10].t == pytest.approx(0.010)
    assert r.topic("/events")[0].data["text"] == "teleop engaged"


def test_a_torn_file_keeps_what_was_flushed(tmp_path):
    path = tmp_path / "run.mcap"
    with Recorder(path, flush_period=1.0) as rec:
        for i in range(3000):  # 3 s of log time at 1 kHz
            rec.write("/tip", i * 0.001, {"i": i})
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.8)])
    r = read_recording(cut)
    assert r.truncated
    got = [m.data["i"] for m in r.topic("/tip")]
    assert got == list(range(len(got)))  # what is there is intact and in order
    assert len(got) >= 2000  # at most the last second of log time is lost


def test_writer_killed_mid_run_loses_at_most_a_second(tmp_path):
    path = tmp_path / "killed.mcap"
    code = (
        "import sys, time\n"
        "from i2snake.recording.mcap_log import Recorder\n"
        f"rec = Recorder({str(path)!r}, flush_period=1.0)\n"
        "i = 0\n"
        "while True:\n"
        "    rec.write('/tick', i * 0.001, {'i': i})\n"
        "    i += 1\n"
        "    if i == 2500:\n"
        "        print('ready', flush=True)\n"
        "    if i >= 2500:\n"
        "        time.sleep(0.0005)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    r = read_recording(path)
    got = [m.data["i"] for m in r.topic("/tick")]
    assert r.truncated and got == list(range(len(got)))
    assert len(got) >= 2000  # everything up to the last whole second of log time survives


def test_not_an_mcap_file(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"hello world, not mcap")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_recording(p)
    with pytest.raises(RecordingError, match="file not found"):
        read_recording(tmp_path / "none.mcap")


def test_a_bit_flip_in_a_chunk_is_reported_not_read_as_data(tmp_path, caplog):
    import io

    import zstandard
    from mcap.records import Chunk
    from mcap.records import Message as McapMessage
    from mcap.stream_reader import StreamReader, breakup_chunk

    path = tmp_path / "run.mcap"
    with Recorder(path, flush_period=0.1) as rec:  # a chunk per 0.1 s: 30 chunks
        for i in range(3000):
            rec.write("/tip", i * 0.001, {"i": i, "x": [i * 0.5, 1.0, 2.0]})
    original = [(m.t, m.data) for m in read_recording(path).messages]
    data = path.read_bytes()
    records = StreamReader(io.BytesIO(data), emit_chunks=True).records
    chunk = [r for r in records if isinstance(r, Chunk)][20]
    start = data.index(chunk.data)
    plain = zstandard.decompress(chunk.data, chunk.uncompressed_size)

    def flipped(off: int) -> bytes:
        b = bytearray(chunk.data)
        b[off] ^= 0x10
        return bytes(b)

    def decodes_to_other_data(off: int) -> bool:
        try:
            return zstandard.decompress(flipped(off), chunk.uncompressed_size) != plain
        except zstandard.ZstdError:
            return False

    # a flip that zstd decompresses without complaint: only the chunk's CRC can tell
    off = next(o for o in range(len(chunk.data) // 3, len(chunk.data)) if decodes_to_other_data(o))
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(data[:start] + flipped(off) + data[start + len(chunk.data) :])
    with caplog.at_level("WARNING"):
        r = read_recording(bad)
    assert not r.truncated and "crc validation failed" in r.reason
    assert "crc validation failed" in caplog.text
    # the reading goes on after the damaged chunk: all but its messages, none altered
    in_chunk = {m.log_time * 1e-9 for m in breakup_chunk(chunk) if isinstance(m, McapMessage)}
    got = [(m.t, m.data) for m in r.messages]
    assert got == [(t, d) for t, d in original if t not in in_chunk]
    assert got[-1] == original[-1] and len(in_chunk) == 101
    (loss,) = r.losses
    assert (loss.t_start, loss.t_end) == (min(in_chunk), max(in_chunk)) and loss.exact


def test_jpeg_timestamp_nanoseconds_stay_below_a_second():
    from i2snake.recording.mcap_log import jpeg_message

    rgb = np.zeros((4, 4, 3), dtype=np.uint8)
    assert jpeg_message(2.9999999999999996, rgb)["timestamp"] == {"sec": 3, "nsec": 0}
    assert jpeg_message(1.25, rgb)["timestamp"] == {"sec": 1, "nsec": 250_000_000}


def _conforms(value, schema: dict) -> bool:
    """``value`` satisfies ``schema`` (the keywords Recorder writes: type, properties, items)."""
    kinds = {
        "object": lambda v: isinstance(v, dict),
        "array": lambda v: isinstance(v, list),
        "boolean": lambda v: isinstance(v, bool),
        "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool),
        "null": lambda v: v is None,
        "string": lambda v: isinstance(v, str),
    }
    t = schema.get("type")
    if t is not None and not any(kinds[k](value) for k in ([t] if isinstance(t, str) else t)):
        return False
    if isinstance(value, dict):
        props = schema.get("properties", {})
        return all(_conforms(v, props[k]) for k, v in value.items() if k in props)
    if isinstance(value, list) and "items" in schema:
        return all(_conforms(v, schema["items"]) for v in value)
    return True


def test_a_channel_schema_does_not_pin_what_its_first_message_leaves_open(tmp_path):
    import json

    from mcap.reader import make_reader

    path = tmp_path / "run.mcap"
    first = {"desired_m": None, "contacts": [], "rcm_error_m": 0.001}
    later = {"desired_m": [0.1, 0.2, 0.3], "contacts": [{"link": "tip", "force_n": 1.5}]}
    with Recorder(path) as rec:
        rec.write("/tip", 0.0, first)
        rec.write("/tip", 0.1, later)
        rec.write("/tip", 0.2, {"desired_m": None, "contacts": [], "rcm_error_m": None})
    with path.open("rb") as f:
        (schema,) = make_reader(f).get_summary().schemas.values()
    doc = json.loads(schema.data)
    assert _conforms(later, doc) and _conforms(first, doc)
    assert all(_conforms(m.data, doc) for m in read_recording(path).topic("/tip"))
    assert not _conforms({"rcm_error_m": "x"}, doc)  # the checker does check


def test_a_recording_without_forces_plots_without_a_legend_warning(tmp_path):
    from i2snake.recording.plots import plot_recording

    path = tmp_path / "run.mcap"
    with Recorder(path) as rec:  # no /wrench, no /contacts: nothing for the forces legend
        rec.write("/tip", 0.0, {"actual_m": [0, 0, 0], "desired_m": None, "rcm_error_m": 0.0})
        rec.write("/mode", 0.0, {"mode": "none"})
    files = plot_recording(path, tmp_path / "plots")  # warnings are errors in the test suite
    assert [p.name for p in files] == ["tip.png", "rcm_error.png", "forces.png", "modes.png"]


def test_every_chunk_names_the_channels_so_far(tmp_path):
    """A chunk read on its own (the others damaged) knows the topic of each of its messages:
    each starts with the Schema and Channel records of every channel registered before it,
    whether the recorder ended it (flush_period) or mcap's writer did (its 1 MiB chunk size)."""
    import io

    from mcap.reader import make_reader
    from mcap.records import Channel, Chunk, Message, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    path = tmp_path / "run.mcap"
    big = "x" * 300_000  # four of these fill a chunk within a flush period
    with Recorder(path, flush_period=0.2) as rec:
        for i in range(400):
            rec.write("/tip", i * 0.001, {"i": i})
            if i % 10 == 0:
                rec.write("/mode", i * 0.001, {"i": i})
            if i % 40 == 5:
                rec.write("/camera", i * 0.001, {"i": i, "data": big})
    data = path.read_bytes()
    chunks = [r for r in StreamReader(io.BytesIO(data), emit_chunks=True).records]
    chunks = [c for c in chunks if isinstance(c, Chunk)]
    assert len(chunks) >= 5  # 3 ended by the flush period (0, 0.2, 0.4 s), the others by size
    seen: dict[int, str] = {}
    for chunk in chunks:
        records = breakup_chunk(chunk, validate_crc=True)
        own = {r.id: r.topic for r in records if isinstance(r, Channel)}
        assert seen.items() <= own.items()  # every earlier channel, unchanged
        assert {r.id for r in records if isinstance(r, Schema)} >= {
            r.schema_id for r in records if isinstance(r, Channel)
        }
        assert {r.channel_id for r in records if isinstance(r, Message)} <= own.keys()
        seen |= own
    assert sorted(seen.values()) == ["/camera", "/mode", "/tip"]
    # the repeats are the spec's identical duplicates: mcap's own reader reads each message once
    with path.open("rb") as f:
        topics = [c.topic for _, c, _ in make_reader(f).iter_messages()]
    assert (topics.count("/tip"), topics.count("/mode"), topics.count("/camera")) == (400, 40, 10)


def test_the_recorder_refuses_an_existing_file_unless_told_to_overwrite(tmp_path):
    path = tmp_path / "r.mcap"
    path.write_bytes(b"kept")
    with pytest.raises(RecordingError, match="already exists"):
        Recorder(path)
    assert path.read_bytes() == b"kept"
    with Recorder(path, overwrite=True) as rec:
        rec.write("/x", 0.0, {"v": 1})
    assert [m.data for m in read_recording(path).messages] == [{"v": 1}]


def test_a_recording_makes_its_folder_and_says_when_it_cannot(tmp_path):
    with Recorder(tmp_path / "runs" / "today" / "r.mcap") as rec:
        rec.write("/tip", 0.0, {"actual_m": [0.0, 0.0, 0.0]})
    assert (tmp_path / "runs" / "today" / "r.mcap").stat().st_size > 0
    (tmp_path / "afile").write_text("x")  # a file where the folder should be
    with pytest.raises(RecordingError, match=r"r\.mcap: cannot make its folder .*afile"):
        Recorder(tmp_path / "afile" / "r.mcap", overwrite=True)  # (said "already exists")
