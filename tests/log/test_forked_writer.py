"""Logs written by a forked process (pbmsim.log.forked): the same bytes, every failure reported
as on the calling thread, and nothing lost to a signal or a death on either side."""

import errno
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import pbmsim.log.forked as forked
import pbmsim.log.writer as writer_module
from pbmsim.errors import LogError
from pbmsim.log import LogWriter, read_log
from pbmsim.log.background import OrderedWorker
from pbmsim.log.writer import PROCESS_FRAME_BYTES

from helpers import default_sigint

pytestmark = pytest.mark.skipif(not forked.AVAILABLE, reason="logs are written by a forked process on Linux only")

REPO = Path(__file__).resolve().parents[2]
RUN = {"scene": "s"}
SCENE = b"s: 1\n"


def started(path: Path, **kwargs) -> LogWriter:
    kwargs.setdefault("flush_seconds", 2.0)
    w = LogWriter(path, **kwargs)
    w.start(run=RUN, scene_name="s.yaml", scene_bytes=SCENE)
    return w


def frame(i: int, n: int = 8) -> tuple[np.ndarray, np.ndarray]:
    x = np.full((n, 3), float(i))
    return x, -x


def test_auto_hands_large_frames_to_a_process_and_small_ones_to_a_thread(tmp_path):
    large = started(tmp_path / "large.mcap")
    particles = PROCESS_FRAME_BYTES // 48 + 1  # 48 bytes a particle in 3-D (x and v)
    large.write_state(0.0, 0, 0, *frame(0, particles))
    small = started(tmp_path / "small.mcap")
    small.write_state(0.0, 0, 0, *frame(0, particles // 2))
    assert isinstance(large._worker, forked.ForkedWorker) and isinstance(small._worker, OrderedWorker)
    for w in (large, small):
        assert len(read_log(w.finish({"status": "ok"})).frames) == 1


def test_prepare_forks_the_writing_process_before_start_only_for_frames_that_go_to_one(tmp_path):
    big, small = PROCESS_FRAME_BYTES, PROCESS_FRAME_BYTES - 1
    cases = {"auto-big": ("auto", big), "auto-small": ("auto", small), "process-small": ("process", small),
             "thread": ("thread", big), "calling": ("calling", big)}
    writers = {name: LogWriter(tmp_path / f"{name}.mcap", flush_seconds=2.0, writes=writes)
               for name, (writes, _) in cases.items()}
    for name, w in writers.items():
        w.prepare(cases[name][1])
    forked_ones = {name for name, w in writers.items() if isinstance(w._worker, forked.ForkedWorker)}
    assert forked_ones == {"auto-big", "process-small"}
    for name, w in writers.items():  # and each still writes a whole log
        w.start(run=RUN, scene_name="s.yaml", scene_bytes=SCENE)
        w.write_state(0.0, 0, 0, *frame(0))
        log = read_log(w.finish({"status": "ok"}))
        assert len(log.frames) == 1 and log.scene_bytes == SCENE


def test_a_prepared_writer_aborted_or_left_before_start_leaves_no_file_and_no_process(tmp_path):
    aborted = LogWriter(tmp_path / "aborted.mcap", flush_seconds=2.0, writes="process")
    aborted.prepare(PROCESS_FRAME_BYTES)
    pids = [aborted._worker.pid]
    aborted.abort()
    with LogWriter(tmp_path / "left.mcap", flush_seconds=2.0, writes="process") as left:
        left.prepare(PROCESS_FRAME_BYTES)
        pids.append(left._worker.pid)
    assert list(tmp_path.iterdir()) == []
    for pid in pids:  # ended and reaped
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_an_unknown_way_of_writing_is_refused(tmp_path):
    with pytest.raises(ValueError, match="writes must be one of auto, process, thread, calling"):
        LogWriter(tmp_path / "run.mcap", writes="elsewhere")


def test_a_killed_writing_process_becomes_a_log_error_that_keeps_the_partial(tmp_path):
    w = started(tmp_path / "run.mcap", writes="process")
    w.write_state(0.0, 0, 0, *frame(0))
    os.kill(w._worker.pid, signal.SIGKILL)
    with pytest.raises(LogError, match="the process writing the log ended unexpectedly while writing /pbmsim/state"):
        for i in range(1, 100):
            w.write_state(i * 0.01, i, 0, *frame(i))
            time.sleep(0.01)
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap.partial"]
    assert read_log(tmp_path / "run.mcap.partial").truncated


def test_an_unexpected_error_in_the_writing_process_is_raised_once_and_the_log_can_still_be_finished(tmp_path):
    w = started(tmp_path / "run.mcap", writes="process")
    calls = {"n": 0}
    real = w._write_message

    def flaky(*args):  # the forked process inherits it, and counts in its own copy
        calls["n"] += 1
        if calls["n"] == 2:
            raise MemoryError("no room for the chunk")
        real(*args)

    w._write_message = flaky
    with pytest.raises(MemoryError, match="no room for the chunk"):
        for i in range(50):
            w.write_state(i * 0.01, i, 0, *frame(i))
            w._worker.wait()
    w.write_state(1.0, 100, 0, *frame(100))
    log = read_log(w.finish({"status": "ok"}))
    # t = 0.01 failed in the process; t = 0.02 was the call that reported it, and was not written.
    assert [f.t for f in log.frames] == [0.0, 1.0]


def test_an_interrupt_while_a_frame_is_half_sent_loses_no_byte_of_it(tmp_path, monkeypatch):
    w = started(tmp_path / "run.mcap", writes="process")
    w.write_state(0.0, 0, 0, *frame(0))
    big = np.arange(3 * 200_000, dtype=np.float64).reshape(-1, 3)  # 9.6 MB: more than the pipe holds
    expected = big.copy()
    real_select = forked.select.select

    def interrupted(readable, writable, *rest):
        if not writable:  # not the wait for room in the pipe
            return real_select(readable, writable, *rest)
        monkeypatch.setattr(forked.select, "select", real_select)
        raise KeyboardInterrupt

    monkeypatch.setattr(forked.select, "select", interrupted)
    with pytest.raises(KeyboardInterrupt):
        w.write_state(0.01, 1, 0, big, big)
    assert w._worker._unsent  # interrupted in the middle of the frame
    big[:] = -1.0  # the run goes on changing its state: the rest of the frame must not change
    log = read_log(w.finish({"status": "interrupted"}))
    assert [f.t for f in log.frames] == [0.0, 0.01]
    assert log.frames[1].x.tobytes() == expected.tobytes() == log.frames[1].v.tobytes()


def test_ctrl_c_to_the_whole_process_group_is_survived_by_the_writing_process_and_the_log_is_finished(tmp_path):
    path = tmp_path / "run.mcap"
    script = (
        "import sys, time, numpy as np\n"
        "from pathlib import Path\n"
        "from pbmsim.log.writer import LogWriter\n"
        "w = LogWriter(Path(sys.argv[1]), flush_seconds=2.0, writes='process')\n"
        "w.start(run={'scene': 'c'}, scene_name='c.yaml', scene_bytes=b'c: 1\\n')\n"
        "i = 0\n"
        "try:\n"
        "    while True:\n"
        "        w.write_state(i * 0.01, i, 0, np.full((5000, 3), float(i)), np.zeros((5000, 3)))\n"
        "        i += 1\n"
        "        if i == 3:\n"
        "            print('ready', flush=True)\n"
        "except KeyboardInterrupt:\n"
        "    w.finish({'status': 'interrupted'})\n"
        "    print(i, flush=True)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    with subprocess.Popen([sys.executable, "-c", script, str(path)], env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, start_new_session=True, preexec_fn=default_sigint) as p:
        assert p.stdout.readline() == b"ready\n"
        os.killpg(p.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the writing process gets it too
        out, err = p.communicate(timeout=60)
    assert p.returncode == 0, err.decode()
    log = read_log(path)
    counted = int(out)  # frames whose write had returned; the interrupt may follow one more
    assert log.status == "interrupted" and len(log.frames) in (counted, counted + 1) and counted >= 3
    assert all(f.x.tobytes() == np.full((5000, 3), float(i)).tobytes() for i, f in enumerate(log.frames))
    assert not math.isnan(log.frames[-1].t)


def test_when_no_process_can_be_made_the_thread_writes_the_log_and_no_descriptor_is_left_open(tmp_path, monkeypatch):
    def no_fork():
        raise BlockingIOError(11, "Resource temporarily unavailable")

    monkeypatch.setattr(forked.os, "fork", no_fork)
    open_before = len(os.listdir("/proc/self/fd"))
    w = started(tmp_path / "run.mcap", writes="process")
    w.write_state(0.0, 0, 0, *frame(0))
    assert isinstance(w._worker, OrderedWorker)
    assert len(os.listdir("/proc/self/fd")) == open_before + 1  # the log file only
    assert len(read_log(w.finish({"status": "ok"})).frames) == 1


def test_one_frame_written_in_a_batch_reaches_the_writing_process_in_one_write(tmp_path, monkeypatch):
    writes = []
    real_writev = os.writev

    def counted(fd, buffers):
        writes.append(fd)
        return real_writev(fd, buffers)

    monkeypatch.setattr(os, "writev", counted)  # only the parent sends with writev
    w = started(tmp_path / "run.mcap", writes="process")
    for i in range(20):
        with w.batch():
            w.write_state(i * 0.01, i, 0, *frame(i))
            w.write_diagnostics(i * 0.01, {"kinetic": float(i)})
            w.write_event(i * 0.01, {"kind": "mark"})
    assert len(writes) == 20
    log = read_log(w.finish({"status": "ok"}))
    assert (len(log.frames), len(log.diagnostics), len(log.events)) == (20, 20, 20)


def test_an_array_sent_through_the_pipe_in_a_batch_is_sent_before_the_run_can_change_it(tmp_path):
    w = started(tmp_path / "run.mcap", writes="process")
    w.write_state(0.0, 0, 0, *frame(0))  # a small first frame: the ring is its smallest
    big = np.arange(3 * 200_000, dtype=np.float64).reshape(-1, 3)  # 9.6 MB: too large for the ring
    expected = big.copy()
    with w.batch():
        w.write_state(0.01, 1, 0, big, big)
        big[:] = -1.0
        w.write_diagnostics(0.01, {"kinetic": 1.0})
    log = read_log(w.finish({"status": "ok"}))
    assert log.frames[1].x.tobytes() == expected.tobytes() == log.frames[1].v.tobytes()


def test_what_a_batch_held_when_it_was_interrupted_is_written_with_the_next_message(tmp_path):
    w = started(tmp_path / "run.mcap", writes="process")
    with pytest.raises(KeyboardInterrupt):
        with w.batch():
            w.write_state(0.0, 0, 0, *frame(0))
            w.write_diagnostics(0.0, {"kinetic": 1.0})
            raise KeyboardInterrupt
    assert w._worker._unsent  # held, not lost
    log = read_log(w.finish({"status": "interrupted"}))
    assert [f.t for f in log.frames] == [0.0] and [d["kinetic"] for d in log.diagnostics] == [1.0]


def test_a_writing_process_syncs_the_log_to_disk_as_it_goes(tmp_path, monkeypatch):
    synced = tmp_path / "synced.txt"
    real_fdatasync = os.fdatasync

    def recorded(fd):  # the forked process inherits it, and records in a file
        real_fdatasync(fd)
        with open(synced, "a") as out:
            out.write(f"{os.getpid()} {os.fstat(fd).st_size}\n")

    monkeypatch.setattr(os, "fdatasync", recorded)
    monkeypatch.setattr(writer_module, "SYNC_BYTES", 1 << 16)
    w = started(tmp_path / "run.mcap", writes="process", chunk_size=1 << 14, compression="none")
    for i in range(20):
        w.write_state(i * 0.01, i, 0, *frame(i, 1000))  # 48 kB a frame
        w._worker.wait()  # then the process has nothing to do: it syncs what it has written
        time.sleep(0.01)  # (unless the next frame is already there when it looks)
    records = [tuple(map(int, line.split())) for line in synced.read_text().splitlines()]
    sizes = [size for _, size in records]
    assert {pid for pid, _ in records} == {w._worker.pid}
    assert len(sizes) >= 3 and sizes == sorted(sizes) and all(b - a >= 1 << 16 for a, b in zip(sizes, sizes[1:]))
    assert len(read_log(w.finish({"status": "ok"})).frames) == 20


def test_a_failed_sync_in_the_writing_process_becomes_a_log_error_that_keeps_the_partial(tmp_path, monkeypatch):
    def failing(fd):
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(os, "fdatasync", failing)
    monkeypatch.setattr(writer_module, "SYNC_BYTES", 1)
    w = started(tmp_path / "run.mcap", writes="process", chunk_size=1 << 14)
    with pytest.raises(LogError, match=r"cannot write the log while writing the log to disk \(Input/output error\)"):
        for i in range(20):
            w.write_state(i * 0.01, i, 0, *frame(i, 1000))
            w._worker.wait()
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap.partial"]


def test_a_finished_logs_writing_process_exits_on_its_own_and_is_reaped(tmp_path):
    w = started(tmp_path / "run.mcap", writes="process")
    w.write_state(0.0, 0, 0, *frame(0))
    pid = w._worker.pid
    w.finish({"status": "ok"})
    deadline = time.monotonic() + 30
    while pid in forked._EXITING and time.monotonic() < deadline:  # reaped once it has exited
        time.sleep(0.01)
        forked._reap_exited()
    with pytest.raises(ChildProcessError):  # no zombie left: it is no child of ours any more
        os.waitpid(pid, os.WNOHANG)
