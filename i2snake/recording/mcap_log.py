"""MCAP recording and reading.

Every channel carries JSON messages with a JSON Schema, so Foxglove opens the files as they
are.  The writer finishes its chunk and flushes the file at least once per second of log time
(``flush_period``), so a process that is killed loses at most the last second.  Every chunk
starts with the Schema and Channel records of all channels so far, so that any intact chunk
can be read on its own when others are damaged.  The reader reads every intact chunk of a
file, past a damaged one (CRC mismatch, garbled lengths, stray bytes) and to a cut-off end, and
says exactly what it could not read (:mod:`i2snake.recording.mcap_salvage`).
"""

from __future__ import annotations

import json
import logging
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from i2snake.errors import I2SnakeError
from i2snake.recording.mcap_salvage import Loss

__all__ = ["Loss", "Message", "Recorder", "Recording", "RecordingError", "read_recording"]

log = logging.getLogger(__name__)

# the config metadata's own key holding a CRC32 of each of its other values: MCAP has no CRC
# for a Metadata record, and a flipped bit in the scenario would replay another run
_CRC_KEY = "_crc32"


class RecordingError(I2SnakeError):
    """A recording cannot be written or read."""


def _plain(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating | float):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def _schema_of(sample: Any) -> dict:
    """A JSON Schema describing ``sample``'s shape (objects, arrays, numbers, strings).

    The schema comes from a channel's first message, so what that message cannot show stays
    open: a ``None`` (a field not set yet, e.g. no tip target before teleop engages) and the
    items of an empty list get ``{}``, which any later value satisfies.
    """
    if sample is None:
        return {}
    if isinstance(sample, dict):
        return {"type": "object", "properties": {k: _schema_of(v) for k, v in sample.items()}}
    if isinstance(sample, list):
        return {"type": "array", "items": _schema_of(sample[0]) if sample else {}}
    if isinstance(sample, bool):
        return {"type": "boolean"}
    if isinstance(sample, int | float):
        return {"type": ["number", "null"]}  # null: a NaN or infinity is written as null
    return {"type": "string"}


class Recorder:
    """Write topics to an MCAP file.

    Args:
        path: Output file.
        flush_period: Longest stretch of log time between two flushes to disk [s].
        metadata: Written once as MCAP metadata (``config``) — the resolved configuration.
        overwrite: Replace a file already at ``path``.  By default an existing file is
            refused (:class:`RecordingError`): a recording is never lost to a repeated command.
    """

    def __init__(
        self,
        path: str | Path,
        flush_period: float = 1.0,
        metadata: dict | None = None,
        overwrite: bool = False,
    ) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        try:  # a folder still to be made is made (runs/today/r.mcap), as --junit's and --plot's
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:  # (a file where a folder of the path should be, too)
            raise RecordingError(
                f"{path}: cannot make its folder {self.path.parent} ({exc.strerror or exc})"
            ) from None
        try:
            # "x": created here, atomically refused if a file is already there
            self._file: BinaryIO = self.path.open("wb" if overwrite else "xb")
        except FileExistsError:
            raise RecordingError(
                f"{path}: already exists; a recording is not overwritten "
                "(choose another name, or remove it first)"
            ) from None
        except OSError as exc:
            raise RecordingError(f"{path}: cannot write ({exc.strerror})") from None
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="i2snake")
        self._channels: dict[str, int] = {}
        self._declarations: list[Any] = []  # the Schema and Channel records, in order
        self._flush_period = flush_period
        self._last_flush = -math.inf
        self.messages = 0
        self._closed = False
        if metadata:
            entries = {k: json.dumps(_plain(v)) for k, v in metadata.items()}
            entries[_CRC_KEY] = json.dumps({k: zlib.crc32(v.encode()) for k, v in entries.items()})
            self._writer.add_metadata("config", entries)

    def write(self, topic: str, t: float, message: dict, schema_name: str | None = None) -> None:
        """Write one message on ``topic`` at log time ``t`` [s].

        ``schema_name`` names the channel's schema on first use (e.g.
        ``foxglove.CompressedImage`` so that Foxglove shows the images); default: the topic.
        """
        if self._closed:
            raise RecordingError(f"{self.path}: recorder is closed")
        msg = _plain(message)
        self._declare_in_new_chunk()
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._register(topic, schema_name, msg)
        ns = round(t * 1e9)
        self._writer.add_message(
            channel_id=cid, log_time=ns, publish_time=ns, data=json.dumps(msg).encode()
        )
        self.messages += 1
        if t - self._last_flush >= self._flush_period:
            self._writer.flush()
            self._last_flush = t

    def _register(self, topic: str, schema_name: str | None, msg: Any) -> int:
        from mcap.records import Channel, Schema

        name = schema_name or topic.strip("/").replace("/", "_") or "root"
        data = json.dumps(_schema_of(msg)).encode()
        sid = self._writer.register_schema(name=name, encoding="jsonschema", data=data)
        cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        self._channels[topic] = cid
        # the same records as the writer's (the spec: records sharing an id must be identical)
        self._declarations += [
            Schema(id=sid, name=name, encoding="jsonschema", data=data),
            Channel(id=cid, topic=topic, message_encoding="json", schema_id=sid, metadata={}),
        ]
        return cid

    def _declare_in_new_chunk(self) -> None:
        """Start a new (empty) chunk with every Schema and Channel record written so far.

        mcap's Writer puts them only into the chunk in progress when they are registered: a
        reader that loses that chunk to damage would not know the topic of any later message.
        The spec allows repeats ("any two channel records sharing a common ID must be
        identical"); they cost about 1 % of a one-second chunk.  The Writer has no public way
        to add records to its chunk, so this reaches its chunk builder (private in mcap 1.x;
        tests/unit/test_recording.py fails if that changes).
        """
        from mcap.records import Schema

        builder = getattr(self._writer, "_Writer__chunk_builder", None)
        if builder is None or builder.count or not self._declarations:
            return
        for record in self._declarations:
            if isinstance(record, Schema):
                builder.add_schema(record)
            else:
                builder.add_channel(record)

    def close(self) -> None:
        """Finish the file (summary and footer). Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class Message:
    """One message read back: topic, log time [s] and the decoded JSON."""

    topic: str
    t: float
    data: dict


@dataclass
class Recording:
    """All intact messages of a file, with what the reader could tell about its integrity.

    Attributes:
        truncated: The file ends early (cut off before the end of its data: a killed writer,
            a partial copy); ``reason`` says where.
        losses: Each stretch of the file that could not be read (a chunk whose CRC does not
            match, garbled lengths, stray bytes, the cut-off end when it held a chunk), with
            the log times it held, in file order.  The messages after a loss are read.
        lost_messages: How many of the file's messages are not in ``messages``, when the file
            was closed (its summary counts them); ``None`` if unknown.
        reason: One line saying all of that ("" for an intact file).
    """

    messages: list[Message]
    metadata: dict[str, Any]
    truncated: bool
    path: str
    reason: str = ""
    losses: list[Loss] = field(default_factory=list)
    lost_messages: int | None = None

    def topic(self, name: str) -> list[Message]:
        """The messages of one topic, in time order."""
        return [m for m in self.messages if m.topic == name]

    @property
    def topics(self) -> list[str]:
        """The topics present."""
        return sorted({m.topic for m in self.messages})

    def field(
        self, topic: str, name: str, width: int | None = None, *, nullable: bool = False
    ) -> np.ndarray:
        """Field ``name`` of every ``topic`` message as floats, in time order.

        Args:
            width: Length of the field's list: the result is ``(n, width)``; ``None``: the
                field is one number and the result is ``(n,)``.
            nullable: The whole field may be ``null`` (e.g. no target yet): a row of NaN.
                A ``null`` in a list is always NaN (that is how a NaN is written).

        Raises:
            RecordingError: naming the file, topic, field and time of the first message whose
                field is missing or of another shape (a foreign or damaged file).
        """
        msgs = self.topic(topic)
        out = np.empty((len(msgs),) if width is None else (len(msgs), width))
        for i, m in enumerate(msgs):
            row = _numbers(m.data, name, width, nullable)
            if isinstance(row, str):
                raise RecordingError(
                    f"{self.path}: {topic} message at t={m.t:.3f} s: field {name!r}: {row}"
                )
            out[i] = row
        return out


def _number(v: Any) -> float | None:
    """``v`` as a float (``null`` → NaN), or None if it is not a number."""
    if v is None:
        return math.nan
    if isinstance(v, int | float) and not isinstance(v, bool):
        try:
            return float(v)
        except OverflowError:  # a JSON integer beyond float range
            return None
    return None


def _numbers(data: Any, name: str, width: int | None, nullable: bool) -> Any:
    """The floats of field ``name`` of ``data``, or a string saying what is wrong with it."""
    if not isinstance(data, dict):
        return f"the message is not a JSON object (got {_brief(data)})"
    if name not in data:
        return "missing"
    v = data[name]
    if v is None and nullable:
        return math.nan
    if width is None:
        x = None if v is None else _number(v)
        return f"expected a number, got {_brief(v)}" if x is None else x
    row = [_number(x) for x in v] if isinstance(v, list) and len(v) == width else None
    if row is None or any(x is None for x in row):
        return f"expected a list of {width} numbers, got {_brief(v)}"
    return row


def _brief(v: Any) -> str:
    text = json.dumps(v)
    return text if len(text) <= 60 else text[:57] + "..."


def read_recording(path: str | Path) -> Recording:
    """Read every intact message of an MCAP file, past damaged records and a cut-off end.

    A damaged record is skipped up to the next record that proves intact (a chunk whose CRC
    matches); each stretch skipped is in ``losses``, all of them in ``reason``, and a warning
    is logged.  A message is never read back altered: a chunk counts only if its CRC matches.

    Raises:
        RecordingError: if the file is missing, is not MCAP at all, or is damaged or cut off
            such that none of its messages can be read.
    """
    from i2snake.recording.mcap_salvage import looks_like_mcap, salvage

    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise RecordingError(f"{path}: file not found") from None
    if not looks_like_mcap(data):
        raise RecordingError(f"{path}: not an MCAP file")
    found = salvage(data)
    losses = list(found.losses)
    out: list[Message] = []
    no_topic: dict[int, int] = {}  # channel id -> messages
    not_json: dict[int, list[float]] = {}  # chunk offset -> log times [s]
    for cid, t_ns, raw, where in found.messages:
        topic = found.channels.get(cid)
        if topic is None:  # its Channel record was lost, and no summary names it
            no_topic[cid] = no_topic.get(cid, 0) + 1
            topic = f"?{cid}"
        try:
            value = json.loads(raw)
        except ValueError:
            not_json.setdefault(where, []).append(t_ns * 1e-9)
            continue
        out.append(Message(topic, t_ns * 1e-9, value))
    for where, ts in not_json.items():
        what = "1 message is" if len(ts) == 1 else f"{len(ts)} messages are"
        losses.append(Loss(where, 0, min(ts), max(ts), True, f"{what} not JSON"))
    meta: dict[str, Any] = {}
    for name, entries, offset, length in found.metadata:
        # ours by its name, or (the name damaged) by the CRCs only the recorder's config has
        if name == "config" or _crc_map(entries)[1] is not None:
            meta, problem = _config(entries)
            if problem:
                losses.append(
                    Loss(offset, length, None, None, True, f"metadata 'config': {problem}")
                )
    losses.sort(key=lambda x: x.offset)
    lost = None if found.message_count is None else max(0, found.message_count - len(out))
    reason = _reason(found, losses, len(data), lost, no_topic)
    if reason:
        n = len(out)
        log.warning("%s: %s; read %d message%s", path, reason, n, "" if n == 1 else "s")
    if not out and (found.truncated or losses) and found.message_count != 0:
        raise RecordingError(f"{path}: {reason}; none of its messages can be read")
    return Recording(out, meta, found.truncated, str(path), reason, losses, lost)


def _config(entries: dict[str, str]) -> tuple[dict[str, Any], str]:
    """The ``config`` metadata decoded, and what is wrong with it ("" if nothing).

    A value whose CRC does not match (or, in a file older than the CRCs, that is not JSON)
    is left out; the others are kept.
    """
    crc_key, crcs = _crc_map(entries)
    out, bad = {}, []
    for key, text in entries.items():
        if key == crc_key:
            continue
        if crcs is not None and crcs.get(key) != zlib.crc32(text.encode()):
            bad.append(key)
            continue
        try:
            out[key] = json.loads(text)
        except ValueError:
            bad.append(key)
    problems = []
    if bad:
        problems.append(f"{', '.join(map(repr, bad))} damaged: left out")
    missing = [k for k in crcs or () if k not in entries]
    if missing:
        problems.append(f"{', '.join(map(repr, missing))} missing")
    if crc_key is not None and crcs is None:
        problems.append("its CRCs are damaged: the values are unverified")
    return out, "; ".join(problems)


def _crc_map(entries: dict[str, str]) -> tuple[str | None, dict | None]:
    """The key of the CRCs and the CRCs; ``(key, None)`` if they are unreadable, ``(None,
    None)`` if there are none (a file older than them).  A damaged key name is found by its
    value: integers for exactly the other keys."""
    if _CRC_KEY in entries:
        try:
            crcs = json.loads(entries[_CRC_KEY])
        except ValueError:
            return _CRC_KEY, None
        return _CRC_KEY, crcs if isinstance(crcs, dict) else None
    for key, text in entries.items():
        if not text.startswith("{"):
            continue
        try:
            value = json.loads(text)
        except ValueError:
            continue
        others = entries.keys() - {key}
        if value.keys() == others and all(type(v) is int for v in value.values()):
            return key, value
    return None, None


def _reason(found: Any, losses: list[Loss], size: int, lost: int | None, no_topic: dict) -> str:
    """One line: what was lost, where the file ends early, what has no topic."""
    tail = [x for x in losses if found.truncated and x.length and x.offset + x.length == size]
    meta = [x for x in losses if x not in tail and x.why.startswith("metadata")]
    holes = [x for x in losses if x not in tail and x not in meta]
    parts = []
    if meta:  # a metadata record has no time and holds no message: say what it is instead
        where = "; ".join(
            f"{x.why} ({x.length} bytes at offset {x.offset})" if x.length else x.why for x in meta
        )
        parts.append(f"recording's metadata is damaged: {where}")
    if holes:
        listed = "; ".join(x.describe() for x in holes[:3])
        if len(holes) > 3:
            listed += f"; and {len(holes) - 3} more"
        count = "" if lost is None else f"{lost} of {found.message_count} messages, "
        parts.append(f"recording is corrupt: lost {count}{listed}")
    if found.truncated:
        cut = f"; lost {tail[0].span()}" if tail else ""
        parts.append(f"recording ends early ({found.end}{cut})")
    if no_topic:
        ids = ", ".join(f"?{cid}" for cid in sorted(no_topic))
        parts.append(
            f"{sum(no_topic.values())} messages have no topic (their Channel records were "
            f"lost): read as {ids}"
        )
    return "; ".join(parts)


def jpeg_message(
    t: float, rgb: np.ndarray, frame_id: str = "tip_camera", quality: int = 70
) -> dict:
    """A ``foxglove.CompressedImage`` (JSON encoding: the JPEG bytes in base64)."""
    import base64
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(rgb, dtype=np.uint8)).save(buf, format="JPEG", quality=quality)
    sec, nsec = divmod(round(t * 1e9), 10**9)  # nsec < 1e9 even when t is a hair below 3.0
    return {
        "timestamp": {"sec": sec, "nsec": nsec},
        "frame_id": frame_id,
        "format": "jpeg",
        "data": base64.b64encode(buf.getvalue()).decode("ascii"),
    }
