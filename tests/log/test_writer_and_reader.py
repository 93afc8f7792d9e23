"""Writing and reading pbmsim logs: round trips, file handling, damage of every kind, interop."""

import errno
import io
import json
import math
import os
import signal
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from pbmsim.errors import LogError
from pbmsim.log import LogWriter, read_log
from pbmsim.log.cdr import STATE_SCHEMA
from log_writing import NAN_PAYLOAD, REPO, RUN, RUN_END, SCENE, assert_frames_are_prefix, frame, write_log

# -- round trips -----------------------------------------------------------------------------


def test_a_finished_log_round_trips_metadata_scene_frames_diagnostics_and_events(tmp_path):
    log = read_log(write_log(tmp_path / "run.mcap"))
    assert (log.run, log.run_end, log.status) == (RUN, RUN_END, "ok")
    assert (log.scene_name, log.scene_bytes) == ("scene.yaml", SCENE)
    assert not log.truncated and log.truncated_after is None
    assert_frames_are_prefix(log, 40)
    assert [d["t"] for d in log.diagnostics] == [f.t for f in log.frames]
    assert log.diagnostics[2] == {"t": 0.02, "kinetic_energy": 1.0, "residual": 1e-12}
    assert log.events == [{"t": i * 0.01, "kind": "collision", "a": i, "b": i + 1} for i in (0, 10, 20, 30)]


@pytest.mark.parametrize("compression", ["lz4", "zstd", "none"])
def test_every_chunk_compression_round_trips_frames_bit_exactly_and_is_recorded_in_the_chunks(tmp_path, compression):
    path = write_log(tmp_path / "run.mcap", frames=60, compression=compression)
    assert_frames_are_prefix(read_log(path), 60)
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert chunks and {c.compression for c in chunks} == {"" if compression == "none" else compression}


def test_state_frames_round_trip_bit_exactly_including_nan_and_negative_zero(tmp_path):
    log = read_log(write_log(tmp_path / "run.mcap", frames=3))
    first = log.frames[0]
    assert struct.pack("<d", first.x[0]) == struct.pack("<d", NAN_PAYLOAD)
    assert struct.pack("<d", first.x[1]) == struct.pack("<d", -0.0)
    assert first.v[0] == np.inf and first.v[1] == -np.inf
    assert first.x.shape == (32,)  # flat row-major (n, d)


def test_non_finite_diagnostics_are_written_as_null_and_numpy_values_as_numbers(tmp_path):
    w = LogWriter(tmp_path / "run.mcap")
    w.start(run=RUN, scene_name="s.yaml", scene_bytes=SCENE)
    w.write_state(0.0, 0, 0, np.zeros(2), np.zeros(2))
    w.write_diagnostics(
        0.0,
        {"e": math.inf, "p": np.float64("nan"), "n": np.int64(3), "m": np.array([1.0, -np.inf])},
    )
    log = read_log(w.finish(RUN_END))
    assert log.diagnostics == [{"t": 0.0, "e": None, "p": None, "n": 3, "m": [1.0, None]}]


def test_messages_carry_simulated_time_in_nanoseconds_and_per_channel_sequence_numbers(tmp_path):
    path = write_log(tmp_path / "run.mcap", frames=25)
    with open(path, "rb") as f:
        seen: dict[str, list] = {}
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            seen.setdefault(channel.topic, []).append(message)
    state = seen["/pbmsim/state"]
    assert [m.sequence for m in state] == list(range(25))
    assert [m.log_time for m in state] == [round(i * 0.01 * 1e9) for i in range(25)]
    assert all(m.publish_time == m.log_time for m in state)
    assert [m.sequence for m in seen["/pbmsim/events"]] == [0, 1, 2]
    assert [m.sequence for m in seen["/pbmsim/diagnostics"]] == list(range(25))


def test_the_file_uses_the_documented_profile_schemas_encodings_and_attachment(tmp_path):
    path = write_log(tmp_path / "run.mcap", frames=2)
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        header, summary = reader.get_header(), reader.get_summary()
        attachment = next(reader.iter_attachments())
    assert header.profile == "pbmsim" and header.library.startswith("pbmsim ")
    channels = {c.topic: (c.message_encoding, summary.schemas[c.schema_id]) for c in summary.channels.values()}
    encoding, schema = channels["/pbmsim/state"]
    assert (encoding, schema.name, schema.encoding) == ("cdr", "pbmsim/msg/State", "ros2msg")
    assert schema.data.decode() == STATE_SCHEMA == "float64 t\nuint64 step\nuint32 layout\nfloat64[] x\nfloat64[] v\n"
    for topic, name in (("/pbmsim/diagnostics", "pbmsim.Diagnostics"), ("/pbmsim/events", "pbmsim.Event")):
        encoding, schema = channels[topic]
        assert (encoding, schema.name, schema.encoding) == ("json", name, "jsonschema")
        assert json.loads(schema.data)["type"] == "object"
    assert (attachment.media_type, attachment.create_time, attachment.log_time) == ("application/yaml", 0, 0)


def test_identical_calls_give_byte_identical_files(tmp_path):
    for flush_seconds in (math.inf, 0.0):
        a = write_log(tmp_path / f"a{flush_seconds}.mcap", flush_seconds=flush_seconds, chunk_size=4096)
        b = write_log(tmp_path / f"b{flush_seconds}.mcap", flush_seconds=flush_seconds, chunk_size=4096)
        assert a.read_bytes() == b.read_bytes()


def test_a_log_with_no_frames_reads_back_empty(tmp_path):
    w = LogWriter(tmp_path / "run.mcap")
    w.start(run=RUN, scene_name="s.yaml", scene_bytes=b"")
    log = read_log(w.finish({"status": "failed", "reason": "bad scene"}))
    assert (log.frames, log.diagnostics, log.events, log.status) == ([], [], [], "failed")


def test_bad_arguments_are_programming_errors_not_log_errors(tmp_path):
    w = LogWriter(tmp_path / "run.mcap")
    with pytest.raises(RuntimeError):
        w.write_state(0.0, 0, 0, np.zeros(2), np.zeros(2))  # before start()
    w.start(run=RUN, scene_name="s.yaml", scene_bytes=SCENE)
    with pytest.raises(ValueError):
        w.write_state(0.0, 0, 0, np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError):
        w.write_state(-1.0, 0, 0, np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError):
        w.write_event(0.0, {"a": 1})  # no kind
    with pytest.raises(TypeError):
        w.finish({"steps": 3})
    w.abort()


# -- file handling ---------------------------------------------------------------------------


def test_an_existing_log_is_refused_without_force(tmp_path):
    path = tmp_path / "run.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(LogError, match="exists; pass --force to overwrite it"):
        LogWriter(path)
    assert path.read_bytes() == b"precious"
    assert not (tmp_path / "run.mcap.partial").exists()


def test_an_existing_partial_log_is_refused_without_force(tmp_path):
    (tmp_path / "run.mcap.partial").write_bytes(b"from a killed run")
    with pytest.raises(LogError, match="partial log from an interrupted run.*--force.*pbmsim replay"):
        LogWriter(tmp_path / "run.mcap")
    assert (tmp_path / "run.mcap.partial").read_bytes() == b"from a killed run"


def test_force_replaces_an_existing_log_and_partial(tmp_path):
    path = tmp_path / "run.mcap"
    path.write_bytes(b"old")
    (tmp_path / "run.mcap.partial").write_bytes(b"older")
    write_log(path, frames=2, force=True)
    assert read_log(path).status == "ok"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


def test_the_log_is_written_to_a_partial_file_and_renamed_on_finish(tmp_path):
    path = tmp_path / "run.mcap"
    w = LogWriter(path)
    w.start(run=RUN, scene_name="s.yaml", scene_bytes=SCENE)
    w.write_state(0.0, 0, 0, np.zeros(2), np.zeros(2))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap.partial"]
    assert w.finish(RUN_END) == path
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


def test_finish_keeps_the_complete_partial_when_the_final_path_appeared_meanwhile(tmp_path):
    path = tmp_path / "run.mcap"
    w = LogWriter(path)
    w.start(run=RUN, scene_name="s.yaml", scene_bytes=SCENE)
    path.write_bytes(b"someone else's")
    with pytest.raises(LogError, match="appeared while this run was writing"):
        w.finish(RUN_END)
    w.abort()  # must not delete a complete log
    assert path.read_bytes() == b"someone else's"
    assert read_log(tmp_path / "run.mcap.partial").status == "ok"


def test_abort_removes_the_partial_file(tmp_path):
    w = LogWriter(tmp_path / "run.mcap")
    w.start(run=RUN, scene_name="s.yaml", scene_bytes=SCENE)
    w.write_state(0.0, 0, 0, np.zeros(2), np.zeros(2))
    w.abort()
    assert list(tmp_path.iterdir()) == []


def test_leaving_a_with_block_without_finish_keeps_written_frames_as_a_truncated_log(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with LogWriter(tmp_path / "run.mcap") as w:
            w.start(run=RUN, scene_name="s.yaml", scene_bytes=SCENE)
            w.write_state(0.5, 1, 0, np.ones(2), np.ones(2))
            raise KeyboardInterrupt
    log = read_log(tmp_path / "run.mcap.partial")
    assert (log.truncated, log.status, log.truncated_after, len(log.frames)) == (True, "truncated", 0.5, 1)
    with pytest.raises(KeyboardInterrupt):
        with LogWriter(tmp_path / "empty.mcap") as w:
            raise KeyboardInterrupt
    assert not (tmp_path / "empty.mcap.partial").exists()


@pytest.mark.parametrize("where", ["directory", "missing-parent"])
def test_a_directory_or_a_missing_parent_directory_is_refused(tmp_path, where):
    path = tmp_path if where == "directory" else tmp_path / "no" / "run.mcap"
    with pytest.raises(LogError, match="directory"):
        LogWriter(path)


def test_a_parent_that_is_a_file_is_refused_as_such(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(LogError, match="notes.txt is a file, not a directory; choose another place"):
        LogWriter(tmp_path / "notes.txt" / "run.mcap")


def test_a_parent_directory_without_write_permission_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(os, "access", lambda path, mode: False)  # root may write anywhere
    with pytest.raises(LogError, match="not writable"):
        LogWriter(tmp_path / "run.mcap")


class FullDisk(io.BufferedWriter):
    """A file on a disk that fills up after ``room`` bytes (or fails with another errno)."""

    def __init__(self, path: Path, room: int, code: int = errno.ENOSPC):
        super().__init__(io.FileIO(path, "xb"))
        self.room, self.code = room, code

    def write(self, data) -> int:
        if len(data) > self.room:
            raise OSError(self.code, os.strerror(self.code))
        self.room -= len(data)
        return super().write(data)


#: flush_seconds = 0 writes and flushes each message as it comes; a tiny positive interval ends a
#: chunk at each message; math.inf writes chunks by size only.
FLUSHES = pytest.mark.parametrize("flush_seconds", [0.0, 1e-9, math.inf], ids=["every-message", "tiny", "by-size"])


@FLUSHES
@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EFBIG], ids=["no-space", "file-too-large"])
@pytest.mark.parametrize("room", [0, 200, 5000])
def test_a_full_disk_or_a_file_size_limit_becomes_a_log_error_and_removes_the_partial(tmp_path, room, code,
                                                                                      flush_seconds):
    with pytest.raises(LogError) as caught:
        write_log(tmp_path / "run.mcap", frames=400, flush_seconds=flush_seconds,
                  open_file=lambda p: FullDisk(p, room, code))
    (problem,) = caught.value.problems
    assert problem.position.file == str(tmp_path / "run.mcap")
    assert problem.message.startswith("disk full or file too large while ")
    assert f"({os.strerror(code)}); the partial log was removed; free some space or choose another place (-o)" in problem.message
    assert list(tmp_path.iterdir()) == []


@FLUSHES
def test_other_write_errors_become_log_errors_and_keep_the_partial(tmp_path, flush_seconds):
    with pytest.raises(LogError, match="cannot write the log.*run.mcap.partial"):
        write_log(tmp_path / "run.mcap", frames=400, flush_seconds=flush_seconds,
                  open_file=lambda p: FullDisk(p, 5000, errno.EIO))
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap.partial"]


def test_leaving_a_with_block_after_a_failed_write_reports_it_and_removes_the_partial(tmp_path):
    with pytest.raises(LogError, match="disk full or file too large"):
        with LogWriter(tmp_path / "run.mcap", flush_seconds=0.0, open_file=lambda p: FullDisk(p, 5000)) as w:
            w.start(run=RUN, scene_name="scene.yaml", scene_bytes=SCENE)
            w.write_state(0.0, 0, 0, *frame(0, 1000))
    assert list(tmp_path.iterdir()) == []


def test_a_killed_run_leaves_a_partial_log_with_every_flushed_frame(tmp_path):
    path = tmp_path / "run.mcap"
    script = (
        "import os, signal, sys, numpy as np\n"
        "from pathlib import Path\n"
        "from pbmsim.log.writer import LogWriter\n"
        "w = LogWriter(Path(sys.argv[1]), flush_seconds=0)\n"
        "w.start(run={'scene': 'k'}, scene_name='k.yaml', scene_bytes=b'k: 1\\n')\n"
        "for i in range(5):\n"
        "    w.write_state(i * 0.5, i, 0, np.full(20000, float(i)), np.zeros(20000))\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run([sys.executable, "-c", script, str(path)], env=env, capture_output=True, timeout=60)
    assert done.returncode == -signal.SIGKILL, done.stderr.decode()
    log = read_log(tmp_path / "run.mcap.partial")
    assert (log.truncated, log.status, log.run_end, log.run) == (True, "truncated", None, {"scene": "k"}), \
        done.stderr.decode()
    assert [f.x.tolist() for f in log.frames] == [[float(i)] * 20000 for i in range(5)]
    assert (log.truncated_after, log.scene_bytes) == (2.0, b"k: 1\n")
