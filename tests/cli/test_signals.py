"""Ctrl-C (SIGINT) and SIGTERM stop every command with one line and exit 130 / 143, whenever they
arrive, and leave no half-written file behind (an interrupted run's log is kept, marked so)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from helpers import default_sigint

from pbmsim.log.reader import read_log

REPO = Path(__file__).resolve().parents[2]
SCENES = REPO / "scenes"
CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}

#: Every command, on small inputs in its own directory (the scenes and a log are copied there).
COMMANDS = {
    "run": ["run", "hanging_cloth.yaml", "-o", "out.mcap", "-q"],
    "validate": ["validate", "hanging_cloth.yaml", "spring_pendulum.yaml"],
    "check": ["check", "spring_pendulum.yaml", "--golden", "golden"],
    "check --update": ["check", "spring_pendulum.yaml", "--golden", "fresh_golden", "--update"],
    "replay": ["replay", "log.mcap"],
    "replay --verify": ["replay", "log.mcap", "--verify"],
    "diff": ["diff", "log.mcap", "log.mcap"],
    "schema": ["schema", "-o", "schema.json"],
    "new": ["new", "fresh", "-o", "fresh.yaml"],
    "plot": ["plot", "log.mcap", "-o", "plot.png"],
    "sweep": ["sweep", "spring_pendulum.yaml", "-o", "sweep", "--set", "solver.dt=0.001,0.002", "-j", "1"],
}
#: (signal, seconds after Python starts running pbmsim): in the middle of the imports, in the
#: command's own work, near its end.
CASES = [(signal.SIGINT, 0.0), (signal.SIGTERM, 0.02), (signal.SIGINT, 0.25), (signal.SIGTERM, 0.25),
         (signal.SIGINT, 0.8), (signal.SIGTERM, 0.8)]

#: The console script's own lines, after touching a mark: the interpreter's start-up before it
#: is not pbmsim's to handle (and takes a varying time on a busy machine).
STARTER = """
import sys
open(sys.argv[1], "w").close()
sys.argv = ["pbmsim", *sys.argv[2:]]
from pbmsim.cli import main
sys.exit(main())
"""


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """The scenes, a log of spring_pendulum and its golden copy."""
    root = tmp_path_factory.mktemp("inputs")
    for name in ("hanging_cloth.yaml", "spring_pendulum.yaml"):
        shutil.copy(SCENES / name, root / name)
    subprocess.run([sys.executable, "-m", "pbmsim", "run", "spring_pendulum.yaml", "-o", "log.mcap", "-q"],
                   cwd=root, check=True, timeout=60)
    (root / "golden").mkdir()
    shutil.copy(root / "log.mcap", root / "golden" / "spring_pendulum.mcap")
    return root


def stop_after(args: list[str], cwd: Path, sig: int, delay: float) -> subprocess.CompletedProcess:
    """Run pbmsim ``args`` in ``cwd`` and send it ``sig`` ``delay`` seconds after its first line."""
    mark = cwd.parent / f"{cwd.name}.started"
    process = subprocess.Popen([sys.executable, "-c", STARTER, str(mark), *args], cwd=cwd, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint)
    deadline = time.monotonic() + 30
    while not mark.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.001)
    time.sleep(delay)
    process.send_signal(sig)
    out, err = process.communicate(timeout=30)
    return subprocess.CompletedProcess(args, process.returncode, out, err)


def assert_no_half_written_file(work: Path, inputs: Path) -> None:
    """Nothing temporary is left; what a command wrote is whole (a run's log: marked)."""
    made = sorted(p for p in work.rglob("*") if p.is_file() and not (inputs / p.relative_to(work)).exists())
    for path in made:
        assert not path.name.endswith(".partial") and not path.name.startswith("."), path
        if path.suffix == ".mcap":
            assert read_log(path).status in ("ok", "interrupted"), path
        elif path.suffix == ".json":
            json.loads(path.read_text())
        elif path.suffix == ".png":
            assert path.read_bytes().endswith(b"IEND\xaeB`\x82"), path
        elif path.suffix == ".yaml":
            import pbmsim

            pbmsim.load(path)
        elif path.suffix == ".csv":
            assert path.read_text().endswith("\n"), path


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_command_stopped_by_a_signal_says_so_in_one_line_and_exits_130_or_143(command, inputs, tmp_path):
    cases = CASES
    works = []
    for i, _ in enumerate(cases):
        work = tmp_path / str(i)
        shutil.copytree(inputs, work)
        works.append(work)
    with ThreadPoolExecutor(len(cases)) as pool:
        results = list(pool.map(lambda c: stop_after(COMMANDS[command], c[1], *c[0]),
                                zip(cases, works)))
    for (sig, delay), work, result in zip(cases, works, results):
        assert_said_in_one_line(result, sig, delay, finished=(0,))
        assert_no_half_written_file(work, inputs)


def assert_said_in_one_line(result: subprocess.CompletedProcess, sig: int, delay: float, *, finished) -> None:
    """Exit 130 / 143 with one line and no traceback, or the command had finished first (an exit
    code in ``finished``) — or, sent at once, the signal came before pbmsim's handlers were in
    place (then Python's own handling shows: killed by SIGTERM, or a bare KeyboardInterrupt that
    no pbmsim handler raised)."""
    where = f"{signal.Signals(sig).name} after {delay} s: exit {result.returncode}, {result.stderr!r}"
    if result.returncode in finished:
        assert "Traceback" not in result.stderr, where
    elif delay <= 0.02 and result.returncode in (-sig, 1) and before_the_handlers(result.stderr):
        pass
    else:
        assert result.returncode == CODES[sig], where
        assert "Traceback" not in result.stderr, where
        assert len(result.stderr.strip().splitlines()) == 1, where


def before_the_handlers(stderr: str) -> bool:
    """Whether ``stderr`` is what Python itself says of a signal before pbmsim handles any:
    nothing (killed by it), or a traceback ending in a plain KeyboardInterrupt not raised by
    pbmsim's handler."""
    text = stderr.strip()
    return text == "" or ("_on_signal" not in text and text.endswith("\nKeyboardInterrupt"))


STARTING = """
import os, signal, sys, threading
sys.argv = ["pbmsim", "validate", "missing.yaml"]
threading.Timer({delay}, os.kill, (os.getpid(), {sig})).start()
from pbmsim.cli import main
main()
"""


@pytest.mark.parametrize("sig", list(CODES))
@pytest.mark.parametrize("delay", [0.002, 0.01, 0.03])
def test_a_signal_while_the_command_line_is_still_importing_is_one_line_not_a_traceback(sig, delay, tmp_path):
    # The signal is sent from inside, so that it surely arrives once Python runs pbmsim's code
    # (what comes before, the interpreter's own start-up, is not pbmsim's to handle).
    result = subprocess.run([sys.executable, "-c", STARTING.format(delay=delay, sig=int(sig))], cwd=tmp_path,
                            capture_output=True, text=True, timeout=30, preexec_fn=default_sigint)
    assert_said_in_one_line(result, sig, delay, finished=(2,))  # 2: it had reported the missing file


LONG = (SCENES / "spring_pendulum.yaml").read_text().replace("duration: 4.0", "duration: 10000.0")


def test_more_signals_while_an_interrupted_run_finishes_its_log_do_not_cut_it_short(tmp_path):
    (tmp_path / "long.yaml").write_text(LONG)
    process = subprocess.Popen([sys.executable, "-m", "pbmsim", "run", "long.yaml", "-o", "long.mcap", "-q"],
                               cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "PBMSIM_FLUSH_SECONDS": "0.05"}, preexec_fn=default_sigint)
    partial = tmp_path / "long.mcap.partial"
    deadline = time.monotonic() + 30
    while not (partial.exists() and partial.stat().st_size > 20_000) and time.monotonic() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    for sig in (signal.SIGTERM, signal.SIGINT) * 20:  # a burst while the log is being finished
        time.sleep(0.002)
        if process.poll() is not None:
            break
        process.send_signal(sig)
    _, err = process.communicate(timeout=30)
    assert process.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert read_log(tmp_path / "long.mcap").status == "interrupted"
    assert not partial.exists()


MANY_FRAMES = (SCENES / "spring_pendulum.yaml").read_text().replace("duration: 4.0", "duration: 500.0")


def interrupted_log(work: Path, delay: float) -> tuple[int, str, Path]:
    """Run a scene that writes small frames flushed one by one, Ctrl-C it ``delay`` s after its
    log has started; (exit code, stderr, log)."""
    (work / "scene.yaml").write_text(MANY_FRAMES.replace("interval: 0.02", "interval: 0.001"))
    process = subprocess.Popen([sys.executable, "-m", "pbmsim", "run", "scene.yaml", "-o", "out.mcap", "-q"],
                               cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=default_sigint, env={**os.environ, "PBMSIM_FLUSH_SECONDS": "0"})
    partial = work / "out.mcap.partial"
    deadline = time.monotonic() + 30
    while not (partial.exists() and partial.stat().st_size > 2000) and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(delay)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    return process.returncode, stderr, work / "out.mcap"


def test_ctrl_c_at_any_moment_of_a_write_leaves_a_log_that_reads_whole(tmp_path):
    # Each message goes to the file as it is written, so a Ctrl-C often lands inside the MCAP
    # writer's own bookkeeping; stopped there, a log would count a message its data does not hold.
    works = [tmp_path / str(i) for i in range(10)]
    for work in works:
        work.mkdir()
    with ThreadPoolExecutor(5) as pool:
        results = list(pool.map(lambda w: interrupted_log(w, 0.05 * works.index(w)), works))
    for code, stderr, log in results:
        assert code == 130 and "Traceback" not in stderr, stderr
        assert read_log(log).status == "interrupted"
