"""The MCAP container of a recording: its records read with the ``mcap`` library, every failure said
with the byte where the file breaks.

The library (``mcap.stream_reader.StreamReader``, ``breakup_chunk``) parses the records, decompresses
the chunks and checks the chunk and data-section CRCs. What it cannot do, we keep, small and here:

- *where a file is cut* (``_check_header``): the library reads past the end of a record without
  noticing (a short read of a body is not an error to it) and does not say at which byte it was, so
  before it reads each record we check that the record's header and the length it declares fit in
  the file: a truncated file is refused (or, with ``--partial``, read up to there) with the byte
  where it ends, and the library never sees a cut record;
- *the summary section's CRC* and the closing magic after the footer, which it does not check.
"""

from __future__ import annotations

import io
import struct
from dataclasses import dataclass, field

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, McapRecord, Message, Metadata
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from wmr.runtime.record.recording import RecordingError

MAGIC = b"\x89MCAP0\r\n"
_KNOWN = frozenset(int(op) for op in Opcode)
# What the library raises on a malformed record body: its own errors, and those of the primitives.
_MALFORMED = (McapError, struct.error, UnicodeDecodeError, ValueError, MemoryError)


class Cut(Exception):
    """The file ends early at byte ``offset`` (power loss, kill -9): everything before it is readable."""

    def __init__(self, offset: int, text: str) -> None:
        super().__init__(text)
        self.offset = offset


@dataclass(slots=True)
class McapContents:
    """What a recording file holds, as the replay needs it (indexes and statistics are not kept)."""

    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[tuple[int, Message]] = field(default_factory=list)  # (offset of its chunk, message)
    meta: dict[str, str] = field(default_factory=dict)  # the "wmr" metadata record


def record_name(op: int) -> str:
    """``MessageIndex`` for 0x07: the record's name as the MCAP specification spells it."""
    if op not in _KNOWN:
        return f"unknown record (opcode 0x{op:02X})"
    return "".join(w.capitalize() for w in Opcode(op).name.split("_"))


def _check_header(data: bytes, pos: int) -> tuple[int, int]:
    """Our own check (see the module doc): the record at ``pos`` fits in the file. Returns the offset
    and end of the next record the library will yield (it skips unknown records unseen: those are
    checked here too); Cut when the file ends before it."""
    end = len(data)
    while True:
        if pos == end:
            raise Cut(end, "the file ends without an MCAP footer: the recording was not closed")
        if end - pos < 9:
            raise Cut(pos, f"file: {end - pos} byte(s) at byte {pos}, too few for a record header")
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if length > end - pos - 9:
            raise Cut(
                pos,
                f"file: {record_name(op)} record at byte {pos} is {length} bytes long, but only "
                f"{end - pos - 9} follow",
            )
        if op in _KNOWN:
            return pos, pos + 9 + length
        pos += 9 + length


def load(path: str, data: bytes, out: McapContents) -> None:
    """Fill ``out`` from the MCAP file ``data``: RecordingError when it is not readable, Cut when it
    ends early (``out`` then holds what came before the cut)."""
    if not data:
        raise RecordingError(f"{path}: empty file (0 bytes): the recording never started writing")
    if len(data) < 8 or data[:8] != MAGIC:
        raise RecordingError(
            f"{path}: not an MCAP file (the first 8 bytes are {data[:8].hex() or 'missing'}, "
            f"expected {MAGIC.hex()})"
        )
    stream = io.BytesIO(data)
    records = StreamReader(stream, emit_chunks=True, validate_crcs=True, record_size_limit=None).records
    summary_start = 0
    data_end = False
    off, end = _check_header(data, 8)
    while True:
        try:
            record = next(records)
        except CRCValidationError:
            raise RecordingError(
                f"{path}: corrupted: the data section (bytes 0 to {off}) fails its CRC check while every "
                "chunk passes its own: bytes were changed in a record between the chunks (message index, "
                "schema, channel, metadata or attachment)"
            ) from None
        except _MALFORMED as exc:
            raise RecordingError(
                f"{path}: corrupt {record_name(data[off])} record at byte {off}: {exc}"
            ) from None
        if stream.tell() != end:  # its fields ran past its length: the library read into the next record
            raise RecordingError(
                f"{path}: corrupt {record_name(data[off])} record at byte {off}: its fields do not fit "
                f"its {end - off - 9} bytes"
            )
        if isinstance(record, Footer):
            if data[end:] != MAGIC:
                raise Cut(end, "the footer is not followed by the closing MCAP magic")
            _check_summary(path, data, record, off, summary_start or off)
            return
        if isinstance(record, DataEnd):
            data_end = True
            summary_start = end
        elif not data_end:  # the summary section repeats schemas and channels: nothing new
            _take(path, record, off, out)
        off, end = _check_header(data, end)


def _take(path: str, record: McapRecord, off: int, out: McapContents) -> None:
    if isinstance(record, Chunk):
        for r in _chunk_records(path, record, off):
            _take(path, r, off, out)
    elif isinstance(record, Message):
        out.messages.append((off, record))
    elif isinstance(record, Channel):
        out.channels[record.id] = record
    elif isinstance(record, Metadata) and record.name == "wmr":
        out.meta = record.metadata


def _chunk_records(path: str, chunk: Chunk, off: int) -> list[McapRecord]:
    try:
        return breakup_chunk(chunk, validate_crc=True)
    except CRCValidationError as exc:
        raise RecordingError(
            f"{path}: the chunk at byte {off} fails its CRC check (expected 0x{exc.expected:08X}, got "
            f"0x{exc.actual:08X}): the file is corrupted there"
        ) from None
    except (
        Exception
    ) as exc:  # the decompressors' own errors (zstandard.ZstdError, lz4's RuntimeError), or a parse
        raise RecordingError(
            f"{path}: the chunk at byte {off} does not decompress ({chunk.compression}: {exc}): "
            "the file is corrupted there"
        ) from None


def _check_summary(path: str, data: bytes, footer: Footer, off: int, start: int) -> None:
    """Our own check (the library does not make it): the summary section's CRC, from its start through
    the footer's two offsets."""
    import zlib

    crc = footer.summary_crc
    if crc and zlib.crc32(data[start : off + 9 + 16]) != crc:
        raise RecordingError(
            f"{path}: corrupted: the summary section (bytes {start} to {off}) fails its CRC check "
            "(the recorded data before it is intact)"
        )
