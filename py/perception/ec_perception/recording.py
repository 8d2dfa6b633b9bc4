"""Reading the project's MCAP recordings, whole or cut off (DESIGN §8).

``mcap.reader.make_reader`` needs a file's summary, which a recording cut off by ``kill -9`` or a
full disk (or the ``<name>.<pid>-<n>.partial`` file a killed ``ec`` leaves) does not have. This
reads records one by one from the start, like ``mcap recover``: everything before the cut comes
back, and a warning says how much ("recovered N messages up to t = … s; the file was cut off").
Chunk CRCs and the data-section CRC are checked; a flipped byte raises :class:`CorruptRecording`
naming the file. The Rust side of the same logic is ``ec_runtime::recording``.

    from ec_perception.recording import read_messages, read_recording

    for m in read_messages("runs/reach.mcap", topics={"/robot/state"}):
        print(m.time_s, m.json()["q"])

    rec = read_recording("runs/reach.mcap")      # everything, grouped by topic
    rec.by_topic["/tf"], rec.schemas["/tf"], rec.metadata["ec.session"], rec.complete
"""

from __future__ import annotations

import io
import json
import os
import struct
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, Optional

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk

MAGIC = b"\x89MCAP0\r\n"


class RecordingError(Exception):
    """A recording could not be read."""


class NotAnMcapFile(RecordingError):
    pass


class CorruptRecording(RecordingError):
    """A CRC mismatch or a malformed record: the file's content changed after it was written."""


class CutOffWarning(UserWarning):
    """The file was cut off; the messages before the cut were recovered."""


@dataclass(frozen=True)
class RecordedMessage:
    topic: str
    schema_name: str
    message_encoding: str
    log_time: int  # ns (simulated time)
    sequence: int
    data: bytes

    @property
    def time_s(self) -> float:
        return self.log_time * 1e-9

    def json(self) -> Any:
        return json.loads(self.data)


@dataclass
class ReadReport:
    messages: int = 0
    last_time_s: Optional[float] = None
    complete: bool = False
    cut_off: Optional[str] = None  # why reading stopped early

    def recovery_line(self) -> Optional[str]:
        if self.cut_off is None:
            return None
        upto = f" up to t = {self.last_time_s:.3f} s" if self.last_time_s is not None else ""
        return f"recovered {self.messages} messages{upto}; the file was cut off ({self.cut_off})"


@dataclass
class Recording:
    path: Path
    messages: list[RecordedMessage]
    schemas: dict[str, str]  # topic -> schema name
    encodings: dict[str, str]  # topic -> message encoding
    metadata: dict[str, dict[str, str]]
    report: ReadReport
    by_topic: dict[str, list[RecordedMessage]] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return self.report.complete


class _Reader:
    def __init__(self, path: os.PathLike | str, topics: Optional[Iterable[str]]):
        self.path = Path(path)
        self.topics = set(topics) if topics is not None else None
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.report = ReadReport()

    def _corrupt(self, offset: int, what: str) -> CorruptRecording:
        return CorruptRecording(f"{self.path}: corrupt recording at byte {offset} (after {self.report.messages} good messages): {what}")

    def _cut(self, reason: str) -> None:
        self.report.cut_off = reason
        warnings.warn(f"{self.path}: {self.report.recovery_line()}", CutOffWarning, stacklevel=4)

    def _message(self, record: Message, offset: int) -> Optional[RecordedMessage]:
        channel = self.channels.get(record.channel_id)
        if channel is None:
            raise self._corrupt(offset, f"message on unknown channel {record.channel_id}")
        if self.topics is not None and channel.topic not in self.topics:
            return None
        schema = self.schemas.get(channel.schema_id)
        return RecordedMessage(channel.topic, schema.name if schema else "", channel.message_encoding, record.log_time, record.sequence, record.data)

    def _take(self, record: Any, offset: int) -> Iterator[RecordedMessage]:
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            if record.schema_id != 0 and record.schema_id not in self.schemas:
                raise self._corrupt(offset, f"channel '{record.topic}' names unknown schema {record.schema_id}")
            self.channels[record.id] = record
        elif isinstance(record, Message):
            message = self._message(record, offset)
            if message is not None:
                yield message
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)

    def messages(self) -> Iterator[RecordedMessage]:
        try:
            f = open(self.path, "rb")
        except OSError as e:
            raise RecordingError(f"cannot read {self.path}: {e.strerror or e}") from e
        with f:
            size = os.fstat(f.fileno()).st_size
            ends_with_magic = False
            if size >= 2 * len(MAGIC):
                f.seek(size - len(MAGIC))
                ends_with_magic = f.read(len(MAGIC)) == MAGIC
                f.seek(0)
            head = f.read(len(MAGIC))
            if head != MAGIC[: len(head)]:
                raise NotAnMcapFile(f"{self.path}: not an MCAP file (it does not start with the MCAP magic bytes)")
            if len(head) < len(MAGIC):
                self._cut(f"it holds only {size} bytes")
                return
            crc = zlib.crc32(head)
            pos = len(head)
            while True:
                start = pos
                if size - pos < 9:
                    self._cut(f"it ends after byte {pos} with no data end record" if size == pos else f"a record header at byte {start} is incomplete")
                    return
                header = f.read(9)
                opcode, length = struct.unpack("<BQ", header)
                pos += 9
                if length > size - pos:
                    if opcode == Opcode.CHUNK and length == 2**64 - 1:  # the writer fills it in when the chunk ends
                        what = f"the chunk at byte {start} was still being written"
                    else:
                        what = f"the record at byte {start} (opcode {opcode:#04x}) needs {length} bytes, {size - pos} remain"
                    if ends_with_magic:
                        raise self._corrupt(start, what)
                    self._cut(what)
                    return
                body = f.read(length)
                pos += length
                if opcode == Opcode.DATA_END:
                    stored = DataEnd.read(ReadDataStream(io.BytesIO(body))).data_section_crc
                    if stored != 0 and stored != crc:
                        raise self._corrupt(start, f"data section CRC mismatch (stored {stored:08x}, computed {crc:08x}): a byte outside the chunks changed")
                    self.report.complete = True
                    if not ends_with_magic:
                        rest = f.read()
                        end = rest.rfind(MAGIC)
                        if end >= 0:  # a whole file, and bytes someone appended after its end
                            extra = len(rest) - end - len(MAGIC)
                            warnings.warn(f"{self.path}: {extra} bytes after the recording's end are not MCAP (appended to it?); ignored", CutOffWarning, stacklevel=3)
                        else:
                            warnings.warn(f"{self.path}: all {self.report.messages} messages read, but the summary after them is cut off", CutOffWarning, stacklevel=3)
                    return
                crc = zlib.crc32(body, zlib.crc32(header, crc))
                stream = ReadDataStream(io.BytesIO(body))
                try:
                    if opcode == Opcode.CHUNK:
                        records = breakup_chunk(Chunk.read(stream), validate_crc=True)
                    elif opcode == Opcode.SCHEMA:
                        records = [Schema.read(stream)]
                    elif opcode == Opcode.CHANNEL:
                        records = [Channel.read(stream)]
                    elif opcode == Opcode.MESSAGE:
                        records = [Message.read(stream, length)]
                    elif opcode == Opcode.METADATA:
                        records = [Metadata.read(stream)]
                    else:
                        records = []
                except Exception as e:  # CRC mismatch, zstd error, malformed record
                    what = "chunk" if opcode == Opcode.CHUNK else f"record (opcode {opcode:#04x})"
                    raise self._corrupt(start, f"{what} at byte {start}: {e}") from e
                for record in records:
                    for message in self._take(record, start):
                        self.report.messages += 1
                        self.report.last_time_s = message.time_s
                        yield message


def read_messages(path: os.PathLike | str, topics: Optional[Iterable[str]] = None) -> Iterator[RecordedMessage]:
    """Yields the messages of a recording in file order (only ``topics`` if given).

    A cut-off file yields what it holds and warns (:class:`CutOffWarning`); a corrupt one raises
    :class:`CorruptRecording` (after the messages before the bad chunk)."""
    yield from _Reader(path, topics).messages()


def read_recording(path: os.PathLike | str, topics: Optional[Iterable[str]] = None) -> Recording:
    """Reads a whole recording into memory (see :func:`read_messages`)."""
    reader = _Reader(path, topics)
    messages = list(reader.messages())
    by_topic: dict[str, list[RecordedMessage]] = {}
    for m in messages:
        by_topic.setdefault(m.topic, []).append(m)
    schemas = {c.topic: (reader.schemas[c.schema_id].name if c.schema_id in reader.schemas else "") for c in reader.channels.values()}
    encodings = {c.topic: c.message_encoding for c in reader.channels.values()}
    return Recording(reader.path, messages, schemas, encodings, reader.metadata, reader.report, by_topic)


__all__ = [
    "CorruptRecording",
    "CutOffWarning",
    "NotAnMcapFile",
    "ReadReport",
    "RecordedMessage",
    "Recording",
    "RecordingError",
    "read_messages",
    "read_recording",
]
