"""Logs written by a forked process (pbmsim.log.forked): the same bytes, every failure reported
as on the calling thread, and nothing lost to a signal or a death on either side."""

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
