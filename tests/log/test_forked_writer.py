"""Logs of large frames, written by a forked process (pbmsim.log.forked): every failure reported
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


#: Particles (3-D) whose frames are large enough to be written by a forked process.
LARGE = PROCESS_FRAME_BYTES // 48 + 1  # 48 bytes a particle in 3-D (x and v)


def frame(i: int, n: int = LARGE) -> tuple[np.ndarray, np.ndarray]:
    x = np.full((n, 3), float(i))
    return x, -x


def writing_processes() -> set[int]:
    """The pids of this process's children (a forked log writer is one)."""
    children = set()
    for task in Path(f"/proc/{os.getpid()}/task").iterdir():
        children |= {int(pid) for pid in (task / "children").read_text().split()}
    return children


def started_in_a_process(path: Path, **kwargs) -> tuple[LogWriter, int]:
    """A started log whose first (large) frame at t = 0 started its writing process; its pid."""
    before = writing_processes()
    w = started(path, **kwargs)
    w.write_state(0.0, 0, 0, *frame(0))
    (pid,) = writing_processes() - before
    return w, pid


def test_a_log_of_large_frames_is_written_by_a_child_process_and_one_of_small_frames_is_not(tmp_path):
    before = writing_processes()
    small = started(tmp_path / "small.mcap")
    small.write_state(0.0, 0, 0, *frame(0, LARGE // 2))
    assert writing_processes() == before
    large, pid = started_in_a_process(tmp_path / "large.mcap")
    for w in (large, small):
        assert len(read_log(w.finish({"status": "ok"})).frames) == 1
    assert pid not in writing_processes()  # ended and reaped by finish()


def test_a_killed_writing_process_becomes_a_log_error_that_keeps_the_partial(tmp_path):
    w, pid = started_in_a_process(tmp_path / "run.mcap")
    os.kill(pid, signal.SIGKILL)
    with pytest.raises(LogError, match="the process writing the log ended unexpectedly while writing /pbmsim/state"):
        for i in range(1, 100):
            w.write_state(i * 0.01, i, 0, *frame(i, 8))
            time.sleep(0.01)
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap.partial"]
    assert read_log(tmp_path / "run.mcap.partial").truncated


def test_an_interrupt_while_a_frame_is_half_sent_loses_no_byte_of_it(tmp_path, monkeypatch):
    w, _ = started_in_a_process(tmp_path / "run.mcap")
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
        "w = LogWriter(Path(sys.argv[1]), flush_seconds=2.0)\n"
        "w.start(run={'scene': 'c'}, scene_name='c.yaml', scene_bytes=b'c: 1\\n')\n"
        "i = 0\n"
        "try:\n"
        "    while True:\n"
        f"        w.write_state(i * 0.01, i, 0, np.full(({LARGE}, 3), float(i)), np.zeros(({LARGE}, 3)))\n"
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
    assert all(f.x.tobytes() == np.full((LARGE, 3), float(i)).tobytes() for i, f in enumerate(log.frames))
    assert not math.isnan(log.frames[-1].t)


def test_when_no_process_can_be_made_the_log_is_written_on_the_calling_thread_and_no_descriptor_is_left_open(
        tmp_path, monkeypatch):
    def no_fork():
        raise BlockingIOError(11, "Resource temporarily unavailable")

    monkeypatch.setattr(forked.os, "fork", no_fork)
    open_before = len(os.listdir("/proc/self/fd"))
    w = started(tmp_path / "run.mcap")
    w.write_state(0.0, 0, 0, *frame(0))
    assert len(os.listdir("/proc/self/fd")) == open_before + 1  # the log file only
    assert len(read_log(w.finish({"status": "ok"})).frames) == 1


def test_one_frame_written_in_a_batch_reaches_the_writing_process_in_one_write(tmp_path, monkeypatch):
    writes = []
    real_writev = os.writev

    def counted(fd, buffers):
        writes.append(fd)
        return real_writev(fd, buffers)

    w, _ = started_in_a_process(tmp_path / "run.mcap")
    monkeypatch.setattr(os, "writev", counted)  # only the parent sends with writev
    for i in range(1, 21):
        with w.batch():
            w.write_state(i * 0.01, i, 0, *frame(i))
            w.write_diagnostics(i * 0.01, {"kinetic": float(i)})
            w.write_event(i * 0.01, {"kind": "mark"})
    assert len(writes) == 20
    log = read_log(w.finish({"status": "ok"}))
    assert (len(log.frames), len(log.diagnostics), len(log.events)) == (21, 20, 20)


def test_an_array_sent_through_the_pipe_in_a_batch_is_sent_before_the_run_can_change_it(tmp_path):
    w, _ = started_in_a_process(tmp_path / "run.mcap")
    big = np.arange(3 * 200_000, dtype=np.float64).reshape(-1, 3)  # 9.6 MB: too large for the ring
    expected = big.copy()
    with w.batch():
        w.write_state(0.01, 1, 0, big, big)
        big[:] = -1.0
        w.write_diagnostics(0.01, {"kinetic": 1.0})
    log = read_log(w.finish({"status": "ok"}))
    assert log.frames[1].x.tobytes() == expected.tobytes() == log.frames[1].v.tobytes()


def test_what_a_batch_held_when_it_was_interrupted_is_written_with_the_next_message(tmp_path):
    w, _ = started_in_a_process(tmp_path / "run.mcap")
    with pytest.raises(KeyboardInterrupt):
        with w.batch():
            w.write_state(0.01, 1, 0, *frame(1, 8))
            w.write_diagnostics(0.01, {"kinetic": 1.0})
            raise KeyboardInterrupt
    log = read_log(w.finish({"status": "interrupted"}))
    assert [f.t for f in log.frames] == [0.0, 0.01] and [d["kinetic"] for d in log.diagnostics] == [1.0]


def test_a_writing_process_syncs_the_log_to_disk_as_it_goes(tmp_path, monkeypatch):
    synced = tmp_path / "synced.txt"
    real_fdatasync = os.fdatasync

    def recorded(fd):  # the forked process inherits it, and records in a file
        real_fdatasync(fd)
        with open(synced, "a") as out:
            out.write(f"{os.getpid()} {os.fstat(fd).st_size}\n")

    monkeypatch.setattr(os, "fdatasync", recorded)
    monkeypatch.setattr(writer_module, "SYNC_BYTES", 1 << 16)
    w, pid = started_in_a_process(tmp_path / "run.mcap", chunk_size=1 << 14, compression="none")
    for i in range(1, 21):
        w.write_state(i * 0.01, i, 0, *frame(i, 1000))  # 48 kB a frame
        time.sleep(0.05)  # the process then has nothing to do: it syncs what it has written
    log = read_log(w.finish({"status": "ok"}))
    records = [tuple(map(int, line.split())) for line in synced.read_text().splitlines()]
    sizes = [size for _, size in records]
    assert {p for p, _ in records} == {pid}
    assert len(sizes) >= 3 and sizes == sorted(sizes) and all(b - a >= 1 << 16 for a, b in zip(sizes, sizes[1:]))
    assert len(log.frames) == 21


def test_a_failed_sync_in_the_writing_process_becomes_a_log_error_that_keeps_the_partial(tmp_path, monkeypatch):
    def failing(fd):
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(os, "fdatasync", failing)
    monkeypatch.setattr(writer_module, "SYNC_BYTES", 1)
    # The failed sync may be reported as early as the first frames that start the process.
    with pytest.raises(LogError, match=r"cannot write the log while writing the log to disk \(Input/output error\)"):
        w, _ = started_in_a_process(tmp_path / "run.mcap", chunk_size=1 << 14)
        for i in range(1, 200):
            w.write_state(i * 0.01, i, 0, *frame(i, 1000))
            time.sleep(0.01)
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap.partial"]
