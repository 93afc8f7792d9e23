"""Writing and reading pbmsim logs: round trips, file handling, damage of every kind, interop."""

import contextlib
import errno
import io
import json
import math
import os
import random
import shutil
import signal
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

import pbmsim.log.forked as forked
import pbmsim.log.writer as writer_module
from pbmsim.errors import LogError
from pbmsim.log import LogWriter, read_log
from pbmsim.log.cdr import STATE_SCHEMA

REPO = Path(__file__).resolve().parents[2]
INTEROP = Path(__file__).resolve().parent / "interop"
RUN = {"pbmsim": "0.1.0", "command": "pbmsim run scene.yaml", "dt": "0.001"}
RUN_END = {"status": "ok", "steps": "40", "wall_seconds": "1.5", "reason": ""}
SCENE = b"# a scene\nparticles:\n  - {x: [0, 0], v: [1, 0]}\n"
NAN_PAYLOAD = np.frombuffer(struct.pack("<Q", 0x7FF8_0000_0BAD_F00D), dtype="<f8")[0]


def bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


def frame(i: int, n: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (n, 2) of frame i, with awkward values sprinkled in."""
    x = np.arange(2 * n, dtype=np.float64).reshape(n, 2) * (i + 1) / 7
    v = -x / 3
    x[0] = [NAN_PAYLOAD, -0.0]
    v[0] = [np.inf, -np.inf]
    return x, v


def write_log(path: Path, frames: int = 40, *, batched: bool = False, prepare: int | None = None, **kwargs) -> Path:
    """Write a typical log: one state and one diagnostics message per frame, a few events;
    ``batched``: each frame's messages in one ``batch()``, as a run's log sink writes them;
    ``prepare``: call ``prepare(prepare)`` (frame bytes) before ``start``, as ``pbmsim run`` does."""
    kwargs.setdefault("flush_seconds", math.inf)  # chunk boundaries by size only: deterministic
    w = LogWriter(path, **kwargs)
    if prepare is not None:
        w.prepare(prepare)
    w.start(run=RUN, scene_name="scene.yaml", scene_bytes=SCENE)
    for i in range(frames):
        t = i * 0.01
        with w.batch() if batched else contextlib.nullcontext():
            w.write_state(t, 10 * i, i // 20, *frame(i))
            w.write_diagnostics(t, {"kinetic_energy": 0.5 * i, "residual": math.nan if i == 3 else 1e-12})
            if i % 10 == 0:
                w.write_event(t, {"kind": "collision", "a": i, "b": i + 1})
    return w.finish(RUN_END)


def assert_frames_are_prefix(log, count: int | None = None) -> None:
    if count is not None:
        assert len(log.frames) == count
    for i, f in enumerate(log.frames):
        x, v = frame(i)
        assert (f.t, f.step, f.layout) == (i * 0.01, 10 * i, i // 20)
        assert bits(f.x) == bits(x) and bits(f.v) == bits(v)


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


#: flush_seconds = 0 writes each message on the calling thread; a tiny positive interval writes
#: and flushes each one on the background thread or in the writing process, where the error then
#: happens (the FullDisk file is inherited by the forked process).
WRITERS = [{"flush_seconds": 0.0}, {"flush_seconds": 1e-9, "writes": "thread"},
           {"flush_seconds": 1e-9, "writes": "process"}]
WRITING_THREADS = pytest.mark.parametrize("where", WRITERS, ids=["calling-thread", "background-thread", "process"])


@WRITING_THREADS
@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EFBIG], ids=["no-space", "file-too-large"])
@pytest.mark.parametrize("room", [0, 200, 5000])
def test_a_full_disk_or_a_file_size_limit_becomes_a_log_error_and_removes_the_partial(tmp_path, monkeypatch, room, code,
                                                                                      where):
    monkeypatch.setattr(writer_module, "_open_exclusive", lambda p: FullDisk(p, room, code))
    with pytest.raises(LogError) as caught:
        write_log(tmp_path / "run.mcap", frames=40, **where)
    (problem,) = caught.value.problems
    assert problem.position.file == str(tmp_path / "run.mcap")
    assert problem.message.startswith("disk full or file too large while ")
    assert f"({os.strerror(code)}); the partial log was removed; free some space or choose another place (-o)" in problem.message
    assert list(tmp_path.iterdir()) == []


@WRITING_THREADS
def test_other_write_errors_become_log_errors_and_keep_the_partial(tmp_path, monkeypatch, where):
    monkeypatch.setattr(writer_module, "_open_exclusive", lambda p: FullDisk(p, 5000, errno.EIO))
    with pytest.raises(LogError, match="cannot write the log.*run.mcap.partial"):
        write_log(tmp_path / "run.mcap", **where)
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap.partial"]


@pytest.mark.parametrize("batched", [False, True], ids=["one-by-one", "batched"])
@pytest.mark.parametrize("writes", ["thread", "process", "process-small-ring", "process-prepared"])
@pytest.mark.parametrize("flush_seconds", [math.inf, 1e-9])
def test_writing_on_the_background_thread_or_process_gives_the_same_bytes_as_on_the_calling_thread(
        tmp_path, monkeypatch, flush_seconds, writes, batched):
    # Enough frames for several chunks of the default size, so chunks close in the background.
    frames = 300
    prepare = None
    if writes == "process-small-ring":  # two frames of shared memory: it wraps every other frame
        monkeypatch.setattr(forked, "RING_MIN", 0)
        monkeypatch.setattr(forked, "_RING_FROM", 0)  # these small frames too
        writes = "process"
    if writes == "process-prepared":  # forked before start: the process writes the header too
        writes, prepare = "process", 1 << 20
    quiet = write_log(tmp_path / "a.mcap", frames=frames, flush_seconds=flush_seconds, writes="calling",
                      chunk_size=1 << 14)
    threaded = write_log(tmp_path / "b.mcap", frames=frames, flush_seconds=flush_seconds, chunk_size=1 << 14,
                         writes=writes, batched=batched, prepare=prepare)
    if flush_seconds == math.inf:  # chunk boundaries by size only: byte for byte the same file
        assert quiet.read_bytes() == threaded.read_bytes()
    a, b = read_log(quiet), read_log(threaded)
    assert len(a.frames) == len(b.frames) == frames
    assert all(f.x.tobytes() == g.x.tobytes() and f.v.tobytes() == g.v.tobytes() for f, g in zip(a.frames, b.frames))


def test_a_failed_background_write_stops_the_next_write_and_leaves_no_thread_behind(tmp_path, monkeypatch):
    import threading

    monkeypatch.setattr(writer_module, "_open_exclusive", lambda p: FullDisk(p, 5000, errno.ENOSPC))
    w = LogWriter(tmp_path / "run.mcap", flush_seconds=1e-9)
    w.start(run=RUN, scene_name="scene.yaml", scene_bytes=SCENE)
    with pytest.raises(LogError, match="disk full or file too large while writing /pbmsim/state"):
        for i in range(1000):
            w.write_state(i * 0.01, i, 0, *frame(i))
    assert i < 1000 and list(tmp_path.iterdir()) == []
    assert not [t for t in threading.enumerate() if t.name == "pbmsim-log"]


def test_leaving_a_with_block_after_a_failed_background_write_reports_it(tmp_path, monkeypatch):
    monkeypatch.setattr(writer_module, "_open_exclusive", lambda p: FullDisk(p, 5000, errno.ENOSPC))
    with pytest.raises(LogError, match="disk full or file too large"):
        with LogWriter(tmp_path / "run.mcap", flush_seconds=1e-9) as w:
            w.start(run=RUN, scene_name="scene.yaml", scene_bytes=SCENE)
            w.write_state(0.0, 0, 0, *frame(0, n=400))  # 12 kB: fails on the thread, reported on leaving
    assert list(tmp_path.iterdir()) == []


def test_an_unexpected_error_on_the_background_thread_is_raised_once_and_the_log_can_still_be_finished(
        tmp_path, monkeypatch):
    import threading

    w = LogWriter(tmp_path / "run.mcap", flush_seconds=2.0)
    w.start(run=RUN, scene_name="scene.yaml", scene_bytes=SCENE)
    calls = {"n": 0}
    real = w._write_message

    def flaky(*args):
        calls["n"] += 1
        if calls["n"] == 2:
            raise MemoryError("no room for the chunk")
        real(*args)

    monkeypatch.setattr(w, "_write_message", flaky)
    with pytest.raises(MemoryError):
        for i in range(50):
            w.write_state(i * 0.01, i, 0, *frame(i))
            w._worker.wait() if w._worker is not None else None
    assert not [t for t in threading.enumerate() if t.name == "pbmsim-log"]
    w.write_state(1.0, 100, 0, *frame(100))  # now on the calling thread
    log = read_log(w.finish(RUN_END))
    # t = 0.01 failed on the thread; t = 0.02 was the call that reported it, and was not written.
    assert [f.t for f in log.frames] == [0.0, 1.0]


@pytest.mark.parametrize("writer", [
    "flush_seconds=0",  # every message handed to the OS before the call returns
    pytest.param("flush_seconds=3600, writes='process'", id="writing-process",  # it outlives the run
                 marks=pytest.mark.skipif(not forked.AVAILABLE, reason="a forked writer on Linux only")),
])
def test_a_killed_run_leaves_a_partial_log_with_every_flushed_frame(tmp_path, writer):
    path = tmp_path / "run.mcap"
    script = (
        "import os, signal, sys, numpy as np\n"
        "from pathlib import Path\n"
        "from pbmsim.log.writer import LogWriter\n"
        f"w = LogWriter(Path(sys.argv[1]), {writer})\n"
        "w.start(run={'scene': 'k'}, scene_name='k.yaml', scene_bytes=b'k: 1\\n')\n"
        "for i in range(5):\n"
        "    w.write_state(i * 0.5, i, 0, np.full(1000, float(i)), np.zeros(1000))\n"  # 16 kB: in the ring
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    # Returns once its output ends: once a writing process, which shares it, has closed the log.
    done = subprocess.run([sys.executable, "-c", script, str(path)], env=env, capture_output=True, timeout=60)
    assert done.returncode == -signal.SIGKILL, done.stderr.decode()
    log = read_log(tmp_path / "run.mcap.partial")
    assert (log.truncated, log.status, log.run_end, log.run) == (True, "truncated", None, {"scene": "k"}), \
        done.stderr.decode()
    assert [f.x.tolist() for f in log.frames] == [[float(i)] * 1000 for i in range(5)]
    assert (log.truncated_after, log.scene_bytes) == (2.0, b"k: 1\n")


# -- damaged and foreign files -----------------------------------------------------------------


def chunk_ends(path: Path) -> list[tuple[int, int]]:
    """(byte where each chunk record ends, its last log time [ns]) from the summary."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return [(c.chunk_start_offset + c.chunk_length, c.message_end_time) for c in summary.chunk_indexes]


def test_a_log_cut_at_any_offset_reads_as_truncated_with_every_complete_chunk_or_raises_log_error(tmp_path):
    path = write_log(tmp_path / "run.mcap", chunk_size=2048)
    data = path.read_bytes()
    ends = chunk_ends(path)
    assert len(ends) > 5
    rng = random.Random(0)
    offsets = {0, 1, 7, 8, 9, len(data) - 1} | {rng.randrange(len(data)) for _ in range(50)}
    offsets |= {end + d for end, _ in ends for d in (-1, 0, 1)}
    cut = tmp_path / "cut.mcap"
    readable = 0
    for offset in sorted(offsets):
        cut.write_bytes(data[:offset])
        try:
            log = read_log(cut)
        except LogError:
            continue
        readable += 1
        assert log.truncated and log.run == RUN and log.scene_bytes == SCENE
        # Only the open (not yet complete) chunk may be lost.
        last = max((t for end, t in ends if end <= offset), default=-1)
        assert_frames_are_prefix(log, sum(1 for i in range(40) if round(i * 0.01 * 1e9) <= last))
    assert readable > len(offsets) // 2


class _no_other_exception:
    """Lets a read succeed or raise LogError; any other exception fails the test."""

    def __enter__(self):
        return self

    def __exit__(self, kind, value, tb):
        return kind is None or issubclass(kind, LogError)


def test_flipped_bytes_anywhere_give_a_log_error_or_the_unchanged_frames(tmp_path):
    path = write_log(tmp_path / "run.mcap", chunk_size=2048)
    data = path.read_bytes()
    rng = random.Random(1)
    bad = tmp_path / "bad.mcap"
    errors = 0
    for offset in sorted({rng.randrange(len(data)) for _ in range(300)} | set(range(len(data) - 40, len(data)))):
        flipped = bytearray(data)
        flipped[offset] ^= 1 << rng.randrange(8)
        bad.write_bytes(flipped)
        with _no_other_exception():
            read_log(bad, validate_crcs=False)  # unchecked: may read wrong values, never crash
        try:
            log = read_log(bad)
        except LogError:
            errors += 1
            continue
        # A flip the CRCs cannot see may only hit bytes that carry no data (e.g. the final magic).
        assert log.run == RUN and log.scene_bytes == SCENE
        assert_frames_are_prefix(log, 40)
    assert errors > 250


def test_a_flip_inside_chunk_data_is_detected_by_the_crc(tmp_path):
    path = write_log(tmp_path / "run.mcap", chunk_size=2048)
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[2]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length - 100] ^= 0x10  # inside the compressed data
    path.write_bytes(data)
    with pytest.raises(LogError, match="corrupt"):
        read_log(path)


def test_a_truncated_log_damaged_in_a_chunk_keeps_the_frames_before_the_damage(tmp_path):
    path = write_log(tmp_path / "run.mcap", chunk_size=2048)
    ends = chunk_ends(path)
    data = bytearray(path.read_bytes()[: ends[-2][0]])  # as if killed: no footer, no last chunk
    data[ends[3][0] - 100] ^= 0x01  # inside the fourth chunk's compressed data
    path.write_bytes(data)
    log = read_log(path)
    assert log.truncated and log.status == "truncated"
    assert_frames_are_prefix(log, sum(1 for i in range(40) if round(i * 0.01 * 1e9) <= ends[2][1]))


def test_a_damaged_scene_attachment_is_detected_in_complete_and_truncated_logs(tmp_path):
    path = write_log(tmp_path / "run.mcap")
    data = bytearray(path.read_bytes())
    data[data.index(SCENE) + 5] ^= 0x20  # the attachment's CRC is not checked by the mcap package
    path.write_bytes(data)
    with pytest.raises(LogError, match="CRC mismatch in attachment 'scene.yaml'"):
        read_log(path)
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogError, match="before the scene attachment.*CRC mismatch in attachment"):
        read_log(path)


def foreign_mcap(path: Path, *, metadata: bool, topic: str = "/camera", schema: str = "sensor_msgs/msg/Image") -> Path:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="another tool 1.0")
        if metadata:
            w.add_metadata("pbmsim.run", {"a": "b"})
            w.add_attachment(0, 0, "scene.yaml", "application/yaml", b"")
        channel = w.register_channel(topic, "cdr", w.register_schema(schema, "ros2msg", b"uint8 a"))
        w.add_message(channel, 0, b"\x00\x01\x00\x00\x07", 0)
        w.finish()
    return path


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: p.write_bytes(b"PK\x03\x04zip archive"), r"not an MCAP file \(it starts with b'PK\\x03\\x04"),
        (lambda p: p.write_bytes(b""), "empty"),
        (lambda p: p.mkdir(), "is a directory"),
        (lambda p: None, "no such file"),
        (lambda p: foreign_mcap(p, metadata=False), "another tool.*no pbmsim.run metadata"),
        (lambda p: foreign_mcap(p, metadata=True), "another tool: no /pbmsim/state channel"),
        (
            lambda p: foreign_mcap(p, metadata=True, topic="/pbmsim/state"),
            "another tool.*sensor_msgs/msg/Image",
        ),
        (lambda p: p.write_bytes(b"\x89MCAP0\r\n"), "nothing to recover"),
    ],
    ids=["zip", "empty", "directory", "missing", "no-metadata", "no-state-channel", "wrong-schema", "magic-only"],
)
def test_files_that_are_not_pbmsim_logs_give_a_log_error_that_says_why(tmp_path, make, message):
    path = tmp_path / "x.mcap"
    make(path)
    with pytest.raises(LogError, match=message) as info:
        read_log(path)
    assert str(path) in str(info.value)


# -- interop -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mcap_core():
    """Node's @mcap/core, installed from the lock file on first use (a second MCAP implementation)."""
    if not (shutil.which("node") and shutil.which("npm")):
        pytest.skip("node and npm are not installed")
    if not (INTEROP / "node_modules" / "@mcap" / "core").is_dir():
        install = subprocess.run(
            ["npm", "ci", "--prefix", str(INTEROP), "--no-audit", "--no-fund"],
            capture_output=True,
            text=True,
            timeout=300,
        )
        if install.returncode != 0:
            pytest.skip(f"npm could not install @mcap/core (no registry?): {install.stderr[-500:]}")

    def read(path: Path) -> dict:
        done = subprocess.run(
            ["node", str(INTEROP / "read_mcap.mjs"), str(path)], capture_output=True, text=True, timeout=60
        )
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout)

    return read


def test_the_typescript_mcap_reader_opens_the_log_with_crc_checks(tmp_path, mcap_core):
    path = write_log(tmp_path / "run.mcap", chunk_size=4096)
    assert mcap_core(path) == {
        "profile": "pbmsim",
        "messages": {"/pbmsim/state": 40, "/pbmsim/diagnostics": 40, "/pbmsim/events": 4},
        "metadata": ["pbmsim.run", "pbmsim.run_end"],
        "attachments": ["scene.yaml"],
    }


GOLDEN_LOGS = sorted((Path(__file__).resolve().parents[2] / "scenes" / "golden").glob("*.mcap"))


@pytest.mark.parametrize("path", GOLDEN_LOGS, ids=[p.stem for p in GOLDEN_LOGS])
def test_every_example_log_opens_in_the_typescript_reader_with_crc_checks(path, mcap_core):
    seen = mcap_core(path)
    log = read_log(path)
    assert seen["messages"]["/pbmsim/state"] == len(log.frames)
    assert seen["messages"].get("/pbmsim/events", 0) == len(log.events)
    assert seen["metadata"] == ["pbmsim.run", "pbmsim.run_end"]
