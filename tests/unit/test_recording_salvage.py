"""Damaged recordings: every intact chunk after a damaged one is read, none altered, and what
was lost is reported exactly (its bytes and its log times).

The expectations come from mcap's own reader of the undamaged file (its summary's Chunk
Index, its chunks' messages), not from the reader under test.
"""

from __future__ import annotations

import io
import json
import struct

import numpy as np
import pytest

from i2snake.recording.mcap_log import Recorder, read_recording

BODY = 9 + 8 + 8 + 8 + 4 + 4 + len("zstd") + 8  # a zstd chunk's records start this far in


def _write(path, n: int = 1000, period: float = 0.1) -> bytes:
    """/tip at 1 kHz and /mode at 100 Hz for ``n`` ms, a chunk per ``period`` [s]."""
    meta = {"scenario": {"name": "s", "duration": n * 1e-3}, "master_csv": "t,x\n0,0\n"}
    with Recorder(path, flush_period=period, metadata=meta) as rec:
        for i in range(n):
            rec.write("/tip", i * 0.001, {"i": i, "x": [i * 0.5, 1.0]})
            if i % 10 == 0:
                rec.write("/mode", i * 0.001, {"mode": "none", "i": i})
    return path.read_bytes()


def _write_without_repeats(path, n: int = 1000) -> bytes:
    """What the recorder wrote before it repeated Schema and Channel records in every chunk:
    each channel only in the chunk of its first message (and in the summary)."""
    from mcap.writer import CompressionType, Writer

    with path.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="i2snake")
        ids: dict[str, int] = {}
        last = -1.0
        for i in range(n):
            t = i * 0.001
            for topic, msg in [("/tip", {"i": i}), ("/mode", {"i": i})][: 1 + (i % 10 == 0)]:
                if topic not in ids:
                    sid = w.register_schema(topic.strip("/"), "jsonschema", b"{}")
                    ids[topic] = w.register_channel(topic, "json", sid)
                ns = round(t * 1e9)
                w.add_message(ids[topic], ns, json.dumps(msg).encode(), ns)
                if t - last >= 0.1:
                    w.flush()
                    last = t
        w.finish()
    return path.read_bytes()


def _index(data: bytes):
    """The undamaged file's chunk index (in file order) and channel topics, per mcap."""
    from mcap.reader import make_reader

    summary = make_reader(io.BytesIO(data)).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    return chunks, {c.id: c.topic for c in summary.channels.values()}


def _in_chunk(data: bytes, ci, channels) -> list[tuple]:
    """The messages of one chunk, decoded by mcap: ``(topic, t [s], data)``."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    record = data[ci.chunk_start_offset : ci.chunk_start_offset + ci.chunk_length]
    chunk = next(iter(StreamReader(io.BytesIO(record), skip_magic=True, emit_chunks=True).records))
    return [
        (channels[m.channel_id], m.log_time * 1e-9, json.loads(m.data))
        for m in breakup_chunk(chunk, validate_crc=True)
        if isinstance(m, Message)
    ]


def _messages(r) -> list[tuple]:
    return [(m.topic, m.t, m.data) for m in r.messages]


def _minus(messages: list[tuple], *lost: list[tuple]) -> list[tuple]:
    gone = {(topic, t) for chunk in lost for topic, t, _ in chunk}
    return [m for m in messages if (m[0], m[1]) not in gone]


def _unclosed(data: bytes) -> bytes:
    """The file as a killed writer leaves it after its last flush: no Data End, no summary."""
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]
    assert data[summary_start - 13] == 0x0F  # the Data End record
    return data[: summary_start - 13]


def _flip(data: bytes, *offsets: int, mask: int = 0x01) -> bytes:
    b = bytearray(data)
    for off in offsets:
        b[off] ^= mask
    return bytes(b)


def _read(tmp_path, data: bytes, name: str = "bad.mcap"):
    path = tmp_path / name
    path.write_bytes(data)
    return read_recording(path)


@pytest.mark.parametrize("closed", [True, False], ids=["closed", "unclosed"])
def test_a_flipped_byte_in_a_chunk_body_loses_that_chunk_alone(tmp_path, closed):
    """Closed, the verified summary names the lost chunk's times; unclosed (a killed writer),
    its own header does."""
    data = _write(tmp_path / "run.mcap")
    chunks, channels = _index(data)
    original = _messages(read_recording(tmp_path / "run.mcap"))
    ci = chunks[len(chunks) // 2]
    lost = _in_chunk(data, ci, channels)
    bad = _flip(data, ci.chunk_start_offset + BODY + ci.compressed_size // 2)
    r = _read(tmp_path, bad if closed else _unclosed(bad))
    assert _messages(r) == _minus(original, lost)  # the chunks after it are read
    assert r.truncated is not closed and r.lost_messages == (len(lost) if closed else None)
    (loss,) = r.losses
    assert (loss.offset, loss.length) == (ci.chunk_start_offset, ci.chunk_length)
    assert loss.exact and (loss.t_start, loss.t_end) == (
        ci.message_start_time * 1e-9,
        ci.message_end_time * 1e-9,
    )
    assert loss.t_start == min(t for _, t, _ in lost) and loss.t_end == max(t for _, t, _ in lost)
    assert f"lost {len(lost)} of {len(original)} messages" in r.reason if closed else True
    assert loss.span() in r.reason and "crc validation failed" in r.reason
    assert r.metadata["scenario"]["name"] == "s"


# offsets into a zstd Chunk record: opcode 0, record length 1-8, message_start_time 9-16,
# message_end_time 17-24, uncompressed_size 25-32, uncompressed_crc 33-36, compression
# name length 37-40, name 41-44, records length 45-52 (MCAP spec, "Chunk (op=0x06)")
SALVAGED = [
    ("opcode", 0, 0x01),  # 0x06 -> 0x07: looks like a Message Index
    ("record length, low byte", 1, 0x01),
    ("record length, high byte", 8, 0x80),
    ("message_start_time", 12, 0x10),
    ("message_end_time, high byte", 24, 0x80),
    ("uncompressed_size, low byte", 25, 0x01),
    ("uncompressed_size, high byte", 32, 0x40),
    ("compression name", 42, 0x02),
    ("records length, low byte", 45, 0x01),
    ("records length, high byte", 52, 0x80),
]
LOST = [("uncompressed_crc", 33, 0x01), ("compression name length", 37, 0x01)]


@pytest.mark.parametrize(("field", "at", "mask"), SALVAGED, ids=[c[0] for c in SALVAGED])
def test_a_flip_in_a_chunk_header_the_crc_can_vouch_for_loses_nothing(tmp_path, field, at, mask):
    """The header is outside the CRC: the chunk is found by its inner fields and its length
    field both, a damaged compression name by its length, and the CRC of its records decides.
    The header's times and sizes are not needed to read it."""
    data = _write(tmp_path / "run.mcap")
    chunks, _ = _index(data)
    original = _messages(read_recording(tmp_path / "run.mcap"))
    ci = chunks[len(chunks) // 2]
    r = _read(tmp_path, _flip(data, ci.chunk_start_offset + at, mask=mask))
    assert _messages(r) == original
    assert not r.losses and not r.truncated and r.reason == "" and r.lost_messages == 0


@pytest.mark.parametrize(("field", "at", "mask"), LOST, ids=[c[0] for c in LOST])
def test_a_flip_in_a_chunk_header_that_hides_the_records_loses_that_chunk(
    tmp_path, field, at, mask
):
    data = _write(tmp_path / "run.mcap")
    chunks, channels = _index(data)
    original = _messages(read_recording(tmp_path / "run.mcap"))
    ci = chunks[len(chunks) // 2]
    r = _read(tmp_path, _flip(data, ci.chunk_start_offset + at, mask=mask))
    assert _messages(r) == _minus(original, _in_chunk(data, ci, channels))
    (loss,) = r.losses
    assert (loss.offset, loss.length, loss.exact) == (ci.chunk_start_offset, ci.chunk_length, True)
    assert (loss.t_start, loss.t_end) == (ci.message_start_time * 1e-9, ci.message_end_time * 1e-9)


@pytest.mark.parametrize("looks_like_a_chunk", [False, True], ids=["random", "chunk-like"])
def test_garbage_between_chunks_is_skipped_and_reported(tmp_path, looks_like_a_chunk):
    """Bytes inserted between two chunks (they also shift the summary: its CRC then fails and
    it is not used).  Nothing is lost; the garbage is reported, bounded by the messages on
    either side of it."""
    data = _write(tmp_path / "run.mcap")
    chunks, _ = _index(data)
    original = _messages(read_recording(tmp_path / "run.mcap"))
    k = len(chunks) // 2
    at = chunks[k].chunk_start_offset
    junk = np.random.default_rng(7).bytes(1000)
    if looks_like_a_chunk:  # a chunk opcode and a length that fits, then noise
        junk = b"\x06" + struct.pack("<Q", 400) + junk[9:]
    r = _read(tmp_path, data[:at] + junk + data[at:])
    assert _messages(r) == original
    assert not r.truncated and r.lost_messages is None  # the shifted summary is not trusted
    (loss,) = r.losses
    assert (loss.offset, loss.length, loss.exact) == (at, 1000, False)
    assert loss.t_start == chunks[k - 1].message_end_time * 1e-9
    assert loss.t_end == chunks[k].message_start_time * 1e-9
    assert f"between t={loss.t_start:.3f} and {loss.t_end:.3f} s" in r.reason


def test_two_damaged_chunks_of_an_unclosed_file(tmp_path):
    """No summary: the two lost ranges come from the damaged chunks' own headers."""
    data = _write(tmp_path / "run.mcap")
    chunks, channels = _index(data)
    original = _messages(read_recording(tmp_path / "run.mcap"))
    a, b = chunks[2], chunks[5]
    bad = _flip(
        data,
        a.chunk_start_offset + BODY + a.compressed_size // 3,
        b.chunk_start_offset + BODY + b.compressed_size // 2,
    )
    r = _read(tmp_path, _unclosed(bad))
    assert _messages(r) == _minus(
        original, _in_chunk(data, a, channels), _in_chunk(data, b, channels)
    )
    assert [(x.offset, x.length, x.t_start, x.t_end, x.exact) for x in r.losses] == [
        (c.chunk_start_offset, c.chunk_length, c.message_start_time * 1e-9,
         c.message_end_time * 1e-9, True)
        for c in (a, b)
    ]  # fmt: skip
    assert r.losses[0].span() in r.reason and r.losses[1].span() in r.reason


def test_the_first_chunks_lost_the_later_ones_still_name_their_topics(tmp_path):
    """The first chunk declares /tip, the second /mode: both lost, in a file no summary
    covers, every later chunk still names both (the recorder repeats them)."""
    data = _write(tmp_path / "run.mcap")
    chunks, channels = _index(data)
    original = _messages(read_recording(tmp_path / "run.mcap"))
    first, second = chunks[0], chunks[1]
    assert [t for t, _, _ in _in_chunk(data, first, channels)] == ["/tip"]
    bad = _flip(data, first.chunk_start_offset + BODY + 5, second.chunk_start_offset + BODY + 50)
    r = _read(tmp_path, _unclosed(bad))
    lost = _in_chunk(data, first, channels) + _in_chunk(data, second, channels)
    assert _messages(r) == _minus(original, lost) and r.topics == ["/mode", "/tip"]
    assert len(r.losses) == 2 and "no topic" not in r.reason


def test_a_file_without_repeated_channels_falls_back_on_its_summary(tmp_path):
    """Files recorded before the repeats: closed, the verified summary names every channel;
    unclosed, the messages whose Channel record was lost keep their channel id as topic and
    the reason says so."""
    data = _write_without_repeats(tmp_path / "old.mcap")
    chunks, channels = _index(data)
    original = _messages(read_recording(tmp_path / "old.mcap"))
    first = chunks[0]  # the first /tip message and the only /tip Channel record but one
    lost = _in_chunk(data, first, channels)
    assert [t for t, _, _ in lost] == ["/tip"]
    bad = _flip(data, first.chunk_start_offset + BODY + 5)
    r = _read(tmp_path, bad, "closed.mcap")
    assert _messages(r) == _minus(original, lost) and "no topic" not in r.reason
    r = _read(tmp_path, _unclosed(bad), "unclosed.mcap")
    tip = {v: k for k, v in channels.items()}["/tip"]
    renamed = [(f"?{tip}" if t == "/tip" else t, s, d) for t, s, d in _minus(original, lost)]
    assert _messages(r) == renamed
    assert f"999 messages have no topic (their Channel records were lost): read as ?{tip}" in (
        r.reason
    )


def test_a_damaged_chunk_and_a_cut_off_end(tmp_path):
    data = _write(tmp_path / "run.mcap")
    chunks, channels = _index(data)
    original = _messages(read_recording(tmp_path / "run.mcap"))
    bad_chunk, last = chunks[3], chunks[-1]
    cut = last.chunk_start_offset + last.chunk_length // 2
    bad = _flip(data, bad_chunk.chunk_start_offset + BODY + 40)[:cut]
    r = _read(tmp_path, bad)
    lost = [_in_chunk(data, c, channels) for c in (bad_chunk, last)]
    assert _messages(r) == _minus(original, *lost)
    assert r.truncated and "recording ends early" in r.reason and "recording is corrupt" in r.reason
    assert [(x.offset, x.length, x.t_start, x.t_end, x.exact) for x in r.losses] == [
        (bad_chunk.chunk_start_offset, bad_chunk.chunk_length,
         bad_chunk.message_start_time * 1e-9, bad_chunk.message_end_time * 1e-9, True),
        (last.chunk_start_offset, cut - last.chunk_start_offset,
         last.message_start_time * 1e-9, last.message_end_time * 1e-9, True),
    ]  # fmt: skip
    assert r.losses[1].span() in r.reason


@pytest.mark.parametrize("opcode", [0x06, 0x0C, 0x0F])  # Chunk, Metadata, Data End
def test_a_file_cut_just_after_a_byte_that_reads_as_an_opcode(tmp_path, opcode):
    """The reader looks for the next intact record by its opcode: a file cut off right after
    such a byte (inside a chunk's compressed data) leaves no length to read.  That is a
    cut-off end, never a traceback (it was one for Metadata, 0x0C)."""
    data = _write(tmp_path / "run.mcap")
    chunks, channels = _index(data)
    original = _messages(read_recording(tmp_path / "run.mcap"))
    last = chunks[-1]
    body = last.chunk_start_offset + BODY
    cuts = [i + 1 for i in range(body, last.chunk_start_offset + last.chunk_length)
            if data[i] == opcode][:20]  # fmt: skip
    assert cuts, "the last chunk holds such a byte"
    for cut in cuts:
        r = _read(tmp_path, data[:cut])
        assert r.truncated
        assert _messages(r) == _minus(original, _in_chunk(data, last, channels))


def test_a_damaged_magic_is_no_reason_to_refuse_the_file(tmp_path):
    data = _write(tmp_path / "run.mcap")
    original = _messages(read_recording(tmp_path / "run.mcap"))
    r = _read(tmp_path, _flip(data, 1))
    assert _messages(r) == original and not r.losses


def test_a_damaged_metadata_value_is_left_out_and_reported(tmp_path):
    """MCAP has no CRC for metadata; the recorder adds one per value, so a flipped bit in
    the scenario is not replayed as another run, and the other values are kept."""
    data = _write(tmp_path / "run.mcap")
    original = _messages(read_recording(tmp_path / "run.mcap"))
    at = data.index(b'"duration": 1.0')
    r = _read(tmp_path, _flip(data, at + len('"duration": '), mask=0x02))  # 1.0 -> 3.0
    assert _messages(r) == original
    assert "scenario" not in r.metadata and r.metadata["master_csv"] == "t,x\n0,0\n"
    (loss,) = r.losses
    assert "metadata 'config': 'scenario' damaged: left out" in loss.why in r.reason
    # no message was lost, and a metadata record has no time: neither is said
    assert r.reason.startswith("recording's metadata is damaged: "), r.reason
    assert "lost 0" not in r.reason and "unknown time" not in r.reason, r.reason


def test_metadata_without_crcs_reads_as_before(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "old.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start(library="i2snake")
        w.add_metadata("config", {"scenario": json.dumps({"name": "s"}), "n": "3"})
        w.finish()
    r = read_recording(path)
    assert r.metadata == {"scenario": {"name": "s"}, "n": 3} and not r.losses


@pytest.mark.parametrize("closed", [True, False], ids=["closed", "unclosed"])
def test_random_bit_flips_lose_only_what_is_reported_and_alter_nothing(tmp_path, closed):
    """Any single bit of a small file flipped: no exception; every message read is one that
    was written, on its topic, in order; every message not read lies in a reported loss; the
    metadata read is as written, and a value left out is reported."""
    data = _write(tmp_path / "run.mcap", n=300, period=0.05)
    first = read_recording(tmp_path / "run.mcap")
    original, metadata = _messages(first), first.metadata
    if not closed:
        data = _unclosed(data)
    rng = np.random.default_rng(2024)
    written = {(topic, t): d for topic, t, d in original}
    order_of = {key: i for i, key in enumerate(written)}
    for bit in rng.choice(len(data) * 8, size=300, replace=False):
        r = _read(tmp_path, _flip(data, int(bit) // 8, mask=1 << int(bit) % 8))
        got = {(topic, t): d for topic, t, d in _messages(r)}
        assert len(got) == len(r.messages), bit  # none twice
        assert all(written.get(key) == d for key, d in got.items()), bit  # none altered
        order = [order_of[key] for key in got]
        assert order == sorted(order), bit
        for _, t in written.keys() - got.keys():
            assert any(
                (x.t_start is None or x.t_start <= t) and (x.t_end is None or t <= x.t_end)
                for x in r.losses
            ), (bit, t, r.reason)
        assert all(metadata[k] == v for k, v in r.metadata.items()), bit
        assert r.metadata == metadata or any("metadata" in x.why.lower() for x in r.losses), bit
        if not r.losses:
            assert got == written, (bit, r.reason)
