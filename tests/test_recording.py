"""ec_perception.recording: whole, cut-off and corrupt MCAP files read back (DESIGN §8)."""

import json
import os
import signal
import struct
import subprocess
import time
import warnings
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from conftest import EC
from ec_perception.recording import (
    CorruptRecording,
    CutOffWarning,
    NotAnMcapFile,
    RecordingError,
    read_messages,
    read_recording,
)

N = 3000


def write_sample(path: Path) -> None:
    """Small zstd chunks, like the recorder's, with a data-section CRC."""
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=16 * 1024, compression=CompressionType.ZSTD, enable_data_crcs=True)
        w.start()
        w.add_metadata("ec.session", {"scene": "test"})
        schema = w.register_schema("ec.Test", "jsonschema", b'{"type":"object"}')
        values = w.register_channel("/test/value", "json", schema)
        other = w.register_channel("/test/other", "json", schema)
        for i in range(N):
            t = i * 1_000_000
            w.add_message(values, t, json.dumps({"i": i, "pad": "x" * (100 + i % 37)}).encode(), t, sequence=i)
            if i % 100 == 0:
                w.add_message(other, t, b'{"k": 1}', t)
        w.finish()


@pytest.fixture
def sample(tmp_path) -> Path:
    path = tmp_path / "sample.mcap"
    write_sample(path)
    return path


def test_a_complete_file_reads_like_make_reader(sample):
    rec = read_recording(sample)
    assert rec.complete and rec.report.cut_off is None
    assert len(rec.by_topic["/test/value"]) == N and len(rec.by_topic["/test/other"]) == N // 100
    assert rec.schemas == {"/test/value": "ec.Test", "/test/other": "ec.Test"}
    assert rec.metadata["ec.session"] == {"scene": "test"}
    with open(sample, "rb") as f:
        theirs = [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert [(m.topic, m.log_time, m.data) for m in rec.messages] == theirs
    only = list(read_messages(sample, topics={"/test/other"}))
    assert len(only) == N // 100 and only[1].json() == {"k": 1} and only[1].time_s == pytest.approx(0.1)


def test_a_cut_off_file_yields_what_it_holds_and_warns(sample, tmp_path):
    data = sample.read_bytes()
    cut = tmp_path / "cut.mcap"
    previous = 0
    # The footer's summary_start; the 13-byte data end record sits just before it.
    (summary_start,) = struct.unpack("<Q", data[-28:-20])
    for at in list(range(0, summary_start - 13, (summary_start - 13) // 61)):
        cut.write_bytes(data[:at])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            rec = read_recording(cut, topics={"/test/value"})
        n = len(rec.messages)
        assert n >= previous, f"cut at {at}"
        previous = n
        assert [m.json()["i"] for m in rec.messages] == list(range(n))
        assert not rec.complete and rec.report.cut_off
        assert any(issubclass(w.category, CutOffWarning) and f"recovered {n} messages" in str(w.message) for w in caught), at
    assert previous > N * 0.9
    # make_reader cannot open such a file at all.
    cut.write_bytes(data[: len(data) // 2])
    with open(cut, "rb") as f, pytest.raises(Exception):  # noqa: B017 (whatever make_reader raises)
        list(make_reader(f).iter_messages())


def test_bytes_appended_after_a_whole_file_are_named_as_such(sample, tmp_path):
    appended = tmp_path / "appended.mcap"
    appended.write_bytes(sample.read_bytes() + b"GARBAGE" * 3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rec = read_recording(appended)
    assert rec.complete and len(rec.by_topic["/test/value"]) == N
    messages = [str(w.message) for w in caught if issubclass(w.category, CutOffWarning)]
    assert len(messages) == 1 and "21 bytes after the recording's end" in messages[0] and "cut off" not in messages[0], messages


def test_a_flipped_byte_in_a_chunk_names_the_file(sample, tmp_path):
    with open(sample, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[2]
    data = bytearray(sample.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length - 50] ^= 0x04
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(CorruptRecording, match="flipped.mcap.*corrupt"):
        read_recording(bad)


def test_foreign_and_missing_files(tmp_path):
    (tmp_path / "notes.mcap").write_text("not an mcap file")
    with pytest.raises(NotAnMcapFile, match="notes.mcap"):
        read_recording(tmp_path / "notes.mcap")
    with pytest.raises(RecordingError, match="missing.mcap"):
        read_recording(tmp_path / "missing.mcap")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.warns(CutOffWarning):
        assert read_recording(tmp_path / "empty.mcap").messages == []


def test_the_partial_file_of_a_killed_recording_is_recovered(tmp_path):
    out = tmp_path / "killed.mcap"
    proc = subprocess.Popen([str(EC), "run", "--duration", "120", "--render-every", "0", "--record", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        partial = []
        while time.time() < deadline:
            partial = list(tmp_path.glob("killed.mcap.*.partial"))
            if partial and partial[0].stat().st_size > 400_000:
                break
            assert proc.poll() is None, "ec ended early"
            time.sleep(0.1)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not out.exists() and len(partial) == 1 and partial[0].name.startswith(f"killed.mcap.{proc.pid}-")
    with pytest.warns(CutOffWarning, match="recovered"):
        rec = read_recording(partial[0])
    states = rec.by_topic["/robot/state"]
    assert len(states) > 100 and rec.metadata["ec.session"]["scene"] == "empty"
    # Every state tick is there up to the cut, 1 kHz.
    times = [m.log_time for m in states]
    assert all(b - a == 1_000_000 for a, b in zip(times, times[1:]))
