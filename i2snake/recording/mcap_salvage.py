"""Reading an MCAP file past damage: every intact record, and where the damage is.

mcap's ``StreamReader`` stops at the first record it cannot read, and everything after it is
lost although it is on disk.  :func:`salvage` walks the records itself and, at a damaged one,
resynchronises on the next record that proves intact, then reports each skipped stretch as a
:class:`Loss`.  What each record can prove (MCAP spec, "Records"):

* A **Chunk** carries a CRC32 of its uncompressed records: when it matches, every Schema,
  Channel and Message in it is as written.  Its header (times, sizes, compression) is not
  covered, so a chunk is located and decoded by its inner fields, both length fields are
  tried, and only the CRC decides.  A resynchronisation lands only on such a chunk, on a
  Metadata record whose fields fill it exactly, or on the Data End record.
* The **summary** (Channels, Statistics, Chunk and Metadata Indexes) is used only when the
  Footer's summary CRC matches it.  It then gives the channels even when their records were
  lost, each lost chunk's time range, and the file's message count.
* Metadata, Message Index, Header and Data End records have no CRC: they are checked for
  shape only.  A chunk's header times name a lost chunk's time range only when they fit
  between the messages read on either side of it.
"""

from __future__ import annotations

import logging
import struct
import zlib
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

MAGIC = b"\x89MCAP0\r\n"

# record opcodes (MCAP spec; the same numbers as mcap.opcode.Opcode)
HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
MESSAGE_INDEX, CHUNK_INDEX, ATTACHMENT, ATTACHMENT_INDEX = 0x07, 0x08, 0x09, 0x0A
STATISTICS, METADATA, METADATA_INDEX, SUMMARY_OFFSET, DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F
_NAMES = {
    HEADER: "Header",
    FOOTER: "Footer",
    SCHEMA: "Schema",
    CHANNEL: "Channel",
    MESSAGE: "Message",
    CHUNK: "Chunk",
    MESSAGE_INDEX: "Message Index",
    CHUNK_INDEX: "Chunk Index",
    ATTACHMENT: "Attachment",
    ATTACHMENT_INDEX: "Attachment Index",
    STATISTICS: "Statistics",
    METADATA: "Metadata",
    METADATA_INDEX: "Metadata Index",
    SUMMARY_OFFSET: "Summary Offset",
    DATA_END: "Data End",
}
_DATA_SECTION = {SCHEMA, CHANNEL, MESSAGE, CHUNK, MESSAGE_INDEX, ATTACHMENT, METADATA, DATA_END}
_COMPRESSIONS = ("zstd", "lz4", "")
_ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
_DATA_END = bytes([DATA_END]) + struct.pack("<Q", 4)  # a Data End record's first 9 bytes
_FOOTER_SIZE = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, summary_crc
_CHUNK_HEAD = struct.Struct("<QQQII")  # start/end time, uncompressed size and crc, name length


@dataclass(frozen=True)
class Loss:
    """A stretch of the file that could not be read.

    Attributes:
        offset: Where it starts, from the start of the file [bytes].
        length: How long it is [bytes]; 0 when the bytes are there but their content is not
            readable (e.g. a message that is not JSON).
        t_start, t_end: Log times [s].  With ``exact`` they are those of the lost chunks
            (from the verified summary's Chunk Index or the chunks' own headers); without it
            they are bounds: the last message read before the stretch and the first after it
            (``None``: no message on that side).
        exact: Whether ``t_start``/``t_end`` are the lost data's own times.
        why: What is wrong there, e.g. ``chunk crc validation failed (...)``.
    """

    offset: int
    length: int
    t_start: float | None
    t_end: float | None
    exact: bool
    why: str

    def span(self) -> str:
        """The time range, e.g. ``t=1.000–1.099 s`` or ``between t=1.099 and 1.300 s``."""
        a, b = self.t_start, self.t_end
        if self.exact and a is not None and b is not None:
            return f"t={a:.3f} s" if a == b else f"t={a:.3f}–{b:.3f} s"
        if a is not None and b is not None:
            return f"between t={a:.3f} and {b:.3f} s"
        if a is not None:
            return f"after t={a:.3f} s"
        if b is not None:
            return f"before t={b:.3f} s"
        return "at an unknown time"

    def describe(self) -> str:
        """One line: the time range, where it is in the file and why it was lost."""
        where = f"{self.length} bytes at offset {self.offset}" if self.length else "at offset"
        where += "" if self.length else f" {self.offset}"
        return f"{self.span()} ({where}: {self.why})"


@dataclass
class Salvage:
    """What :func:`salvage` read from a file.

    Attributes:
        channels: Channel id → topic, from intact chunks, the verified summary and (no CRC)
            Channel records outside chunks, in that order of precedence.
        messages: ``(channel id, log time [ns], data, chunk offset [bytes])`` in file order.
        metadata: ``(name, entries, offset [bytes], length [bytes])`` of each Metadata record.
        losses: The stretches that could not be read, in file order.
        truncated: The file ends before its Data End record (cut off) and has no verified
            footer.
        end: Why the file ends early ("" if it does not).
        message_count: The file's number of messages per its verified summary, or ``None``.
    """

    channels: dict[int, str] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes, int]] = field(default_factory=list)
    metadata: list[tuple[str, dict[str, str], int, int]] = field(default_factory=list)
    losses: list[Loss] = field(default_factory=list)
    truncated: bool = False
    end: str = ""
    message_count: int | None = None


def looks_like_mcap(buf: bytes) -> bool:
    """The file starts with the MCAP magic, or (the magic damaged) with a Header record."""
    if buf[:8] == MAGIC:
        return True
    return len(buf) >= 8 + 9 + 8 and buf[8] == HEADER and _header(buf, 8, len(buf)) is not None


def salvage(buf: bytes) -> Salvage:
    """Every record of the MCAP file ``buf`` that proves intact, and what could not be read."""
    n = len(buf)
    out = Salvage()
    summary = _Summary.read(buf)
    limit = summary.data_end if summary else n
    strict = True  # a file of ours (or of unknown origin): an unknown record is damage
    good_chunks: list[tuple[int, int, int]] = []  # offset, first and last log time [ns]
    read_chunks: set[int] = set()
    outside: dict[int, str] = {}  # channels from records outside chunks (no CRC)
    holes: list[_Hole] = []
    hole: _Hole | None = None
    ahead: dict[int, _Good] = {}  # records already parsed by a look-ahead
    found_end = False
    pos = 8
    while pos < limit:
        rec = ahead.pop(pos, None) or _record(buf, pos, limit, strict)
        if isinstance(rec, _Bad):
            if hole is None:
                hole = _Hole(pos, rec.why)
            if rec.times:
                hole.times.append(rec.times)
            nxt = None
            if rec.extent is not None and rec.extent <= limit:
                after = _record(buf, rec.extent, limit, strict) if rec.extent < limit else None
                if rec.extent == limit or isinstance(after, _Good):
                    nxt = rec.extent
                    if isinstance(after, _Good):
                        ahead[nxt] = after
            if nxt is None:
                nxt, found = _resync(buf, pos + 1, limit, hole)
                if found is not None:
                    ahead[nxt] = found
            pos = nxt
            continue
        if hole is not None:
            hole.end = pos
            holes.append(hole)
            hole = None
        if rec.op == HEADER and rec.library is not None:
            strict = rec.library == "i2snake"
        elif rec.op == CHUNK:
            read_chunks.add(pos)
            for cid, topic in rec.channels.items():
                out.channels.setdefault(cid, topic)
            out.messages += [(c, t, d, pos) for c, t, d in rec.messages]
            if rec.messages:
                times = [t for _, t, _ in rec.messages]
                good_chunks.append((pos, min(times), max(times)))
        elif rec.op == CHANNEL:
            outside.setdefault(*next(iter(rec.channels.items())))
        elif rec.op == MESSAGE:
            out.messages += [(c, t, d, pos) for c, t, d in rec.messages]
        elif rec.op == METADATA:
            out.metadata.append((rec.name, rec.entries, pos, rec.end - pos))
        pos = rec.end
        if rec.op in (DATA_END, FOOTER):
            found_end = True
            break
    if hole is not None:
        hole.end = pos
        holes.append(hole)
    if summary:
        for cid, topic in summary.channels.items():
            out.channels.setdefault(cid, topic)
        out.message_count = summary.message_count
    for cid, topic in outside.items():
        out.channels.setdefault(cid, topic)
    out.truncated = not found_end and summary is None
    tail = holes[-1] if holes and out.truncated and holes[-1].end == n else None
    if out.truncated:
        out.end = _why_it_ends(buf, tail)
    out.losses = _losses(holes, tail, good_chunks, read_chunks, summary, out.metadata)
    return out


def _why_it_ends(buf: bytes, tail: _Hole | None) -> str:
    n = len(buf)
    if tail is None:
        return f"cut off after {n} bytes, between two records"
    op = buf[tail.start]
    what = _NAMES.get(op, f"a record (opcode 0x{op:02x})")
    return f"cut off after {n} bytes, inside a {what} record at offset {tail.start}"


@dataclass
class _Hole:
    start: int
    why: str
    end: int = 0
    times: list[tuple[int, int]] = field(default_factory=list)  # chunk headers seen in it [ns]


def _losses(
    holes: list[_Hole],
    tail: _Hole | None,
    good_chunks: list[tuple[int, int, int]],
    read_chunks: set[int],
    summary: _Summary | None,
    metadata: list[tuple[str, dict[str, str], int, int]],
) -> list[Loss]:
    """The holes as losses, with the best time range known for each."""
    out = []
    for h in holes:
        before = [t1 for off, _, t1 in good_chunks if off < h.start]
        after = [t0 for off, t0, _ in good_chunks if off >= h.end]
        lo, hi = (max(before) if before else None), (min(after) if after else None)
        exact_times = None
        why = h.why
        if summary is not None:
            chunks = [c for c in summary.chunks if h.start <= c[0] < h.end]
            metas = [m for m in summary.metadata if h.start <= m[0] < h.end]
            if not chunks and not metas:
                # only index records were there (the verified index says so): nothing recorded
                log.info("%d bytes at offset %d unreadable (%s); no data in them", h.end - h.start,
                         h.start, h.why)  # fmt: skip
                continue
            if chunks:
                exact_times = (min(c[2] for c in chunks), max(c[3] for c in chunks))
            if metas:
                why += "; it held metadata " + ", ".join(repr(m[2]) for m in metas)
        else:
            sane = [
                (t0, t1)
                for t0, t1 in h.times
                if (lo is None or t0 >= lo) and (hi is None or t1 <= hi)
            ]
            if sane:
                exact_times = (min(t0 for t0, _ in sane), max(t1 for _, t1 in sane))
            elif h is tail and not h.times:
                continue  # a torn record after the last chunk (e.g. its Message Index): no data
        if h is tail:
            why = "the file ends inside it (cut off)"
        if exact_times is not None:
            loss = Loss(h.start, h.end - h.start, exact_times[0] * 1e-9, exact_times[1] * 1e-9,
                        True, why)  # fmt: skip
        else:
            loss = Loss(h.start, h.end - h.start, None if lo is None else lo * 1e-9,
                        None if hi is None else hi * 1e-9, False, why)  # fmt: skip
        out.append(loss)
    if summary is not None:  # a chunk the index names but the walk neither read nor lost
        for off, length, t0, t1 in summary.chunks:
            if off not in read_chunks and not any(h.start <= off < h.end for h in holes):
                out.append(Loss(off, length, t0 * 1e-9, t1 * 1e-9, True,
                                "chunk not found where the file's index puts it"))  # fmt: skip
    got = {(m[2], m[3]) for m in metadata}
    if summary is not None:
        for off, length, name in summary.metadata:
            if (off, length) not in got and not any(h.start <= off < h.end for h in holes):
                out.append(Loss(off, length, None, None, True,
                                f"metadata {name!r} not found where the index puts it"))  # fmt: skip
    return sorted(out, key=lambda x: x.offset)


# --- records -------------------------------------------------------------------------------


class _Short(Exception):
    """A field does not fit where it should."""


@dataclass
class _Good:
    op: int
    end: int
    channels: dict[int, str] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    name: str = ""
    entries: dict[str, str] = field(default_factory=dict)
    library: str | None = None


@dataclass
class _Bad:
    why: str
    extent: int | None = None  # where the record ends, if its length field is believable
    times: tuple[int, int] | None = None  # a chunk header's start/end time [ns]


class _Fields:
    """Little-endian fields of ``buf[pos:end]``, read in order."""

    def __init__(self, buf: bytes, pos: int, end: int) -> None:
        self.buf, self.pos, self.end = buf, pos, end

    def take(self, n: int) -> bytes:
        if n > self.end - self.pos:
            raise _Short
        self.pos += n
        return self.buf[self.pos - n : self.pos]

    def unpack(self, fmt: str) -> tuple:
        return struct.unpack(fmt, self.take(struct.calcsize(fmt)))

    def string(self) -> str:
        (n,) = self.unpack("<I")
        try:
            return self.take(n).decode("utf-8")
        except UnicodeDecodeError:
            raise _Short from None


def _u64(buf: bytes, pos: int) -> int:
    return struct.unpack_from("<Q", buf, pos)[0]


def _record(buf: bytes, pos: int, limit: int, strict: bool) -> _Good | _Bad:
    """The record at ``pos`` (which must end by ``limit``), or why it is not readable.

    ``strict``: a file of ours, whose records are never extended and never of an unknown
    kind: fields that do not fill a record exactly, or an unknown opcode, are damage.
    """
    if limit - pos < 9:
        return _Bad(f"{limit - pos} bytes, too few for a record")
    op, length = buf[pos], _u64(buf, pos + 1)
    outer = pos + 9 + length
    name = _NAMES.get(op, f"opcode 0x{op:02x}")
    if op == CHUNK:
        return _chunk(buf, pos, limit, need_crc=False)
    if op == METADATA:
        return _metadata(buf, pos, limit, strict)
    why = f"{name} record of {length} bytes runs past the end of the file"
    if op in _FIELDED and (op != HEADER or pos == 8):
        rec = _fielded(buf, pos, outer, limit, op, strict and op != HEADER)
        if rec is not None:
            return rec
        why = f"{name} record is malformed"
    elif outer <= limit:
        if op == MESSAGE and length >= 22:  # outside a chunk (no CRC: as it is)
            cid, _, t, _ = struct.unpack_from("<HIQQ", buf, pos + 9)
            return _Good(MESSAGE, outer, messages=[(cid, t, bytes(buf[pos + 31 : outer]))])
        if op == FOOTER and outer + 8 == len(buf) and buf[outer:] == MAGIC:
            return _Good(FOOTER, outer)  # a file with no Data End record
        if not strict and op not in _DATA_SECTION:
            return _Good(op, outer)  # an extension record: skipped, as the spec says
        why = f"no record of the data section starts here ({name})"
    return _reinterpret(buf, pos, limit, _Bad(why, outer if outer <= limit else None))


def _reinterpret(buf: bytes, pos: int, limit: int, bad: _Bad) -> _Good | _Bad:
    """A record that is not what its opcode says may be a chunk whose opcode byte is damaged
    (its CRC tells: a chunk's opcode and length are outside it), or a Metadata record (when
    its fields fill exactly what its length says and a record follows)."""
    rec = _chunk(buf, pos, limit, need_crc=True)
    if isinstance(rec, _Good):
        return rec
    meta = _metadata(buf, pos, limit, strict=True)
    if isinstance(meta, _Good) and meta.end == pos + 9 + _u64(buf, pos + 1):
        if _plausible(buf, meta.end, limit):
            return meta
    return _Bad(bad.why, bad.extent if bad.extent is not None else rec.extent, rec.times)


_FIELDED = {HEADER, SCHEMA, CHANNEL, MESSAGE_INDEX, ATTACHMENT, DATA_END}


def _fielded(buf: bytes, pos: int, outer: int, limit: int, op: int, strict: bool) -> _Good | None:
    """A record of the ``_FIELDED`` kinds, located by its fields (its length field may be
    damaged: :func:`_settle` decides), or ``None``."""
    f = _Fields(buf, pos + 9, limit)
    good = _Good(op, 0)
    try:
        if op == HEADER:
            f.string()
            good.library = f.string()
        elif op == SCHEMA:
            f.unpack("<H")
            f.string()
            f.string()
            f.take(f.unpack("<I")[0])
        elif op == CHANNEL:
            cid, _ = f.unpack("<HH")
            good.channels[cid] = f.string()
            f.string()
            f.take(f.unpack("<I")[0])
        elif op == MESSAGE_INDEX:
            _, n = f.unpack("<HI")
            if n % 16:
                return None
            f.take(n)
        elif op == ATTACHMENT:
            f.unpack("<QQ")
            f.string()
            f.string()
            f.take(f.unpack("<Q")[0])
            f.unpack("<I")
        elif op == DATA_END:
            f.unpack("<I")
    except _Short:
        return None
    end = _settle(buf, f.pos, outer, limit, strict)
    if end is None:
        return None
    good.end = end
    return good


def _settle(buf: bytes, inner: int, outer: int, limit: int, strict: bool) -> int | None:
    """Where a record ends: where its fields end (``inner``) and its length field says
    (``outer``) agree, or one is damaged and the one after which a record starts wins.
    Fields ending before the length says are, in a file not of ours, fields that a later
    version of the spec adds."""
    if inner == outer:
        return inner
    if _plausible(buf, inner, limit):
        return inner
    if not strict and inner < outer <= limit and _plausible(buf, outer, limit):
        return outer
    return None


def _header(buf: bytes, pos: int, limit: int) -> _Good | None:
    """The Header record at ``pos`` (8), or ``None``."""
    return _fielded(buf, pos, pos + 9 + _u64(buf, pos + 1), limit, HEADER, strict=False)


def _metadata(buf: bytes, pos: int, limit: int, strict: bool) -> _Good | _Bad:
    """A Metadata record, by its fields and its length field both (either may be damaged)."""
    if limit - pos < 9:  # (e.g. a file cut off just after a byte that reads as its opcode)
        return _Bad("Metadata record is cut off in its length")
    outer = pos + 9 + _u64(buf, pos + 1)
    extent = outer if outer <= limit else None
    f = _Fields(buf, pos + 9, limit)
    try:
        name = f.string()
        (size,) = f.unpack("<I")
        end = f.pos + size
        if end > limit:
            raise _Short
        f.end = end
        entries = {}
        while f.pos < end:
            key = f.string()
            entries[key] = f.string()
    except _Short:
        return _Bad("Metadata record is malformed", extent)
    settled = _settle(buf, end, outer, limit, strict)
    if settled is None:
        return _Bad("Metadata record's fields and length disagree", extent)
    return _Good(METADATA, settled, name=name, entries=entries)


def _plausible(buf: bytes, pos: int, limit: int) -> bool:
    """A record could start at ``pos``: a known opcode whose length fits, or the end."""
    if pos == limit:
        return True
    return (
        limit - pos >= 9
        and buf[pos] in _NAMES
        and buf[pos] != HEADER
        and pos + 9 + _u64(buf, pos + 1) <= limit
    )


def _chunk(buf: bytes, pos: int, limit: int, need_crc: bool) -> _Good | _Bad:
    """A Chunk record whose records' CRC matches, located by its inner fields and its length
    field both (either may be damaged); ``need_crc``: one without a CRC does not count."""
    if limit - pos < 9 + _CHUNK_HEAD.size:
        return _Bad("Chunk record is cut off in its header")
    outer = pos + 9 + _u64(buf, pos + 1)
    extent = outer if outer <= limit else None
    t0, t1, size, crc, name_len = _CHUNK_HEAD.unpack_from(buf, pos + 9)
    name_at = pos + 9 + _CHUNK_HEAD.size
    if name_len > 16 or limit - name_at < name_len + 8:
        return _Bad(f"Chunk header is damaged (a compression name of {name_len} bytes)", extent)
    raw = bytes(buf[name_at : name_at + name_len])
    name = raw.decode("utf-8", "replace")
    # a damaged name: the well-known one of that length, if any (the CRC checks the guess)
    names = [name] if name in _COMPRESSIONS else [c for c in _COMPRESSIONS if len(c) == name_len]
    times = (t0, t1) if names and t0 <= t1 else None
    data_at = name_at + name_len + 8
    inner = data_at + _u64(buf, name_at + name_len)
    ends = [e for e in (inner, outer) if data_at <= e <= limit]
    if not ends:
        return _Bad(
            f"Chunk record of {outer - pos} bytes runs past the end of the file", None, times
        )
    if not names:
        return _Bad(f"Chunk has an unknown compression {name!r}", extent, times)
    why = ""
    for end in dict.fromkeys(ends):
        for comp in names:
            try:
                channels, messages = _records(
                    _decompress(comp, buf[data_at:end], size), crc, size, need_crc
                )
            except _Damaged as exc:
                why = why or str(exc)
                continue
            if end == inner and outer != inner and outer <= limit:
                # the inner length is the chunk's, unless a record starts only after the outer
                if not _plausible(buf, inner, limit) and _plausible(buf, outer, limit):
                    end = outer
            return _Good(CHUNK, end, channels=channels, messages=messages)
    return _Bad(why, extent if extent is not None else (inner if inner <= limit else None), times)


class _Damaged(Exception):
    """A chunk's content is not what was written."""


def _decompress(comp: str, data: bytes, size: int) -> bytes:
    """The uncompressed records; never more than ``size`` or the zstd frame's stated size."""
    if comp == "":
        return bytes(data)
    if comp == "lz4":
        try:
            import lz4.frame
        except ImportError:
            raise _Damaged("an lz4 chunk, and lz4 is not installed (pip install lz4)") from None
        try:
            return lz4.frame.decompress(bytes(data))
        except RuntimeError as exc:
            raise _Damaged(f"lz4: {exc}") from None
    import zstandard

    if bytes(data[:4]) != _ZSTD_MAGIC:
        raise _Damaged("chunk data is not a zstd frame")
    try:
        cap = max(size, zstandard.frame_content_size(data))
        reader = zstandard.ZstdDecompressor().stream_reader(data)
        parts, total = [], 0
        while piece := reader.read(1 << 20):
            total += len(piece)
            if total > cap:
                raise _Damaged(f"chunk decompresses to more than its {cap} bytes")
            parts.append(piece)
    except zstandard.ZstdError as exc:
        raise _Damaged(f"zstd: {exc}") from None
    return b"".join(parts)


def _records(
    data: bytes, crc: int, size: int, need_crc: bool
) -> tuple[dict[int, str], list[tuple[int, int, bytes]]]:
    """The channels and messages of a chunk's uncompressed records, once their CRC matches."""
    if crc:
        actual = zlib.crc32(data)
        if actual != crc:
            raise _Damaged(f"chunk crc validation failed (expected {crc}, calculated {actual})")
    elif need_crc or len(data) != size:
        raise _Damaged("chunk has no CRC to prove it intact")
    channels: dict[int, str] = {}
    messages: list[tuple[int, int, bytes]] = []
    pos, n = 0, len(data)
    try:
        while pos < n:
            if n - pos < 9:
                raise _Short
            op, length = data[pos], _u64(data, pos + 1)
            end = pos + 9 + length
            if end > n:
                raise _Short
            if op == CHANNEL:
                f = _Fields(data, pos + 9, end)
                cid, _ = f.unpack("<HH")
                channels[cid] = f.string()
            elif op == MESSAGE:
                if length < 22:
                    raise _Short
                cid, _, t, _ = struct.unpack_from("<HIQQ", data, pos + 9)
                messages.append((cid, t, data[pos + 31 : end]))
            pos = end
    except _Short:
        raise _Damaged("chunk records are malformed (though their CRC matches)") from None
    return channels, messages


def _resync(buf: bytes, start: int, limit: int, hole: _Hole) -> tuple[int, _Good | None]:
    """The first position from ``start`` where an intact Chunk, Metadata or Data End record
    starts (and that record), or ``(limit, None)``.  Chunk headers seen on the way whose
    compression is known go into ``hole.times``."""
    nxt = {op: buf.find(bytes([op]), start, limit) for op in (CHUNK, METADATA, DATA_END)}
    while True:
        live = [p for p in nxt.values() if p >= 0]
        if not live:
            return limit, None
        q = min(live)
        op = buf[q]
        nxt[op] = buf.find(bytes([op]), q + 1, limit)
        if op == CHUNK:
            rec = _chunk(buf, q, limit, need_crc=True)
            if isinstance(rec, _Bad):
                if rec.times is not None and rec.extent is not None:
                    hole.times.append(rec.times)
                continue
            return q, rec
        if op == METADATA:
            rec = _metadata(buf, q, limit, strict=True)
            if isinstance(rec, _Good) and _plausible(buf, rec.end, limit):
                return q, rec
            continue
        if buf[q : q + 9] == _DATA_END and q + 13 <= limit:
            after = q + 13
            if after == limit or (
                limit - after >= 9 and buf[after] in (SCHEMA, CHANNEL, STATISTICS, CHUNK_INDEX,
                                                      METADATA_INDEX, ATTACHMENT_INDEX,
                                                      SUMMARY_OFFSET, FOOTER)
            ):  # fmt: skip
                return q, _Good(DATA_END, after)


# --- the summary ---------------------------------------------------------------------------


@dataclass
class _Summary:
    """The summary section, read only when the Footer's summary CRC matches it."""

    data_end: int  # where the data section ends (the summary starts, or the footer)
    channels: dict[int, str]
    chunks: list[tuple[int, int, int, int]]  # offset, length [bytes], start, end time [ns]
    metadata: list[tuple[int, int, str]]  # offset, length [bytes], name
    message_count: int | None

    @classmethod
    def read(cls, buf: bytes) -> _Summary | None:
        n = len(buf)
        fpos = n - 8 - _FOOTER_SIZE
        if fpos < 8 or buf[n - 8 :] != MAGIC or buf[fpos] != FOOTER or _u64(buf, fpos + 1) != 20:
            return None
        start, offsets, crc = struct.unpack_from("<QQI", buf, fpos + 9)
        if crc == 0 or not (start == 0 or 8 < start <= fpos) or offsets > fpos:
            return None
        if zlib.crc32(buf[start or fpos : fpos + 25]) != crc:
            log.info("the summary's CRC does not match: not used")
            return None
        out = cls(start or fpos, {}, [], [], None)
        pos, end = start, (offsets or fpos) if start else 0
        try:
            while pos < end:
                op, length = buf[pos], _u64(buf, pos + 1)
                f = _Fields(buf, pos + 9, pos + 9 + length)
                if op == CHANNEL:
                    cid, _ = f.unpack("<HH")
                    out.channels[cid] = f.string()
                elif op == CHUNK_INDEX:
                    t0, t1, off, size = f.unpack("<QQQQ")
                    out.chunks.append((off, size, t0, t1))
                elif op == METADATA_INDEX:
                    off, size = f.unpack("<QQ")
                    out.metadata.append((off, size, f.string()))
                elif op == STATISTICS:
                    (out.message_count,) = f.unpack("<Q")
                pos += 9 + length
        except (_Short, struct.error):
            log.info("the summary is malformed although its CRC matches: not used")
            return None
        return out
