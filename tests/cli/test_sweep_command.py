"""`pbmsim sweep`: every combination of --set values and solvers, one log each and a CSV row per
run; the process pool and Dask give the same bits as a sequential sweep; mistakes are one message
and exit 2; a run that blows up is a failed row, not a crashed sweep."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from helpers import SWING, default_sigint
from pbmsim.cli import app
from pbmsim.log import read_log

SETS = ["--set", "solver.dt=0.01,0.005", "--set", "forces.spring.ks=100,1000"]
LOGS = [
    "swing-0_solver.dt=0.01_forces.spring.ks=100.mcap",
    "swing-1_solver.dt=0.01_forces.spring.ks=1000.mcap",
    "swing-2_solver.dt=0.005_forces.spring.ks=100.mcap",
    "swing-3_solver.dt=0.005_forces.spring.ks=1000.mcap",
]


def pbmsim(*args: str | Path, env: dict | None = None):
    result = CliRunner().invoke(app, [str(a) for a in args], env=env)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


def rows(directory: Path) -> list[dict]:
    with open(directory / "sweep.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_a_2x2_sweep_writes_four_logs_and_one_csv_row_per_run(scene, tmp_path):
    out = tmp_path / "out"
    result = pbmsim("sweep", scene, *SETS, "-j", "2", "-o", out)
    assert result.exit_code == 0, result.output
    assert result.stdout.endswith(f"4 runs: 4 ok; wrote {out / 'sweep.csv'}\n")
    assert sorted(p.name for p in out.iterdir()) == sorted(LOGS + ["sweep.csv"])
    table = rows(out)
    assert [(r["run"], r["log"], r["solver.dt"], r["forces.spring.ks"], r["method"], r["status"]) for r in table] == [
        ("0", LOGS[0], "0.01", "100", "verlet", "ok"),
        ("1", LOGS[1], "0.01", "1000", "verlet", "ok"),
        ("2", LOGS[2], "0.005", "100", "verlet", "ok"),
        ("3", LOGS[3], "0.005", "1000", "verlet", "ok"),
    ]
    assert [r["steps"] for r in table] == ["100", "100", "200", "200"]
    assert all(r["frames"] == "11" and float(r["energy_drift"]) == float(r["energy_end"]) - float(r["energy_start"])
               for r in table)
    log = read_log(out / LOGS[3])
    assert log.status == "ok" and "ks: 1000" in log.scene_bytes.decode() and "dt: 0.005" in log.scene_bytes.decode()


def test_each_log_of_a_sweep_verifies_against_its_own_overridden_scene(scene, tmp_path):
    out = tmp_path / "out"
    assert pbmsim("sweep", scene, "--set", "forces.spring.ks=10", "-o", out, "--quiet").exit_code == 0
    result = pbmsim("replay", out / "swing-0_forces.spring.ks=10.mcap", "--verify")
    assert result.exit_code == 0 and result.stdout == "verified 11 frames bit-identical\n"


def test_the_process_pool_gives_the_same_bits_as_a_sequential_sweep(scene, tmp_path):
    env = {"SOURCE_DATE_EPOCH": "0"}  # wall times written as 0: whole files comparable
    for jobs in ("1", "2"):
        result = pbmsim("sweep", scene, *SETS, "--solver", "verlet,rk4", "-j", jobs, "-o", tmp_path / jobs, env=env)
        assert result.exit_code == 0, result.output
    assert (tmp_path / "1" / "sweep.csv").read_bytes() == (tmp_path / "2" / "sweep.csv").read_bytes()
    logs = sorted(p.name for p in (tmp_path / "1").glob("*.mcap"))
    assert len(logs) == 8
    for name in logs:
        assert (tmp_path / "1" / name).read_bytes() == (tmp_path / "2" / name).read_bytes(), name


@pytest.mark.parametrize("solvers", [["--solver", "rk4,verlet"], ["--solver", "rk4", "--solver", "verlet"]],
                         ids=["comma-list", "repeated"])
def test_solvers_are_swept_as_the_last_dimension(scene, tmp_path, solvers):
    result = pbmsim("sweep", scene, "--set", "solver.dt=0.01", *solvers, "-j", "1", "-o", tmp_path / "o")
    assert result.exit_code == 0, result.output
    assert [(r["log"], r["method"]) for r in rows(tmp_path / "o")] == [
        ("swing-0_solver.dt=0.01_rk4.mcap", "rk4"),
        ("swing-1_solver.dt=0.01_verlet.mcap", "verlet"),
    ]


def test_a_run_that_blows_up_is_a_failed_row_not_a_crashed_sweep(scene, tmp_path):
    out = tmp_path / "out"
    result = pbmsim("sweep", scene, "--set", "forces.spring.ks=10,1e9", "-j", "2", "-o", out)
    assert result.exit_code == 3, result.output
    assert result.stdout.endswith(f"2 runs: 1 ok, 1 failed; wrote {out / 'sweep.csv'}\n")
    ok, failed = rows(out)
    assert (ok["status"], failed["status"]) == ("ok", "failed")
    assert "the state became non-finite" in failed["reason"] and int(failed["frames"]) < 11
    assert read_log(out / failed["log"]).status == "failed"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--set", "forces.sprng.ks=1,2"], "--set forces.sprng.ks: forces has no entry named or of type 'sprng'; "
                                           "its entries: 0 (type gravity), 1 (type spring)"),
        (["--set", "forces.spring.kss=1,2"], "--set forces.spring.kss: unknown field 'kss' (did you mean 'ks'?) "
                                             "(allowed: a, b, kd, ks, name, rest, type)"),
        (["--set", "solver.dt=0.01,-1"], "--set solver.dt=-1: 'dt' must be greater than 0; got -1"),
        (["--set", "solver.dt"], "--set solver.dt: give KEY=VALUE or KEY=V1,V2,..., e.g. --set solver.dt=0.01,0.005"),
        (["--solver", "rk5"], "--solver: unknown solver 'rk5' (did you mean 'rk45'?); choose one of: euler, midpoint, "
                              "rk4, symplectic_euler, verlet, implicit_euler, rk45, dop853, radau, bdf"),
        (["--set", "forces.spring.ks=1", "--set", "forces.1.ks=2"],
         "--set forces.1.ks: names the same field as --set forces.spring.ks; set only one of them"),
        (["-j", "0"], "--jobs: must be a whole number >= 1; got 0"),
        (["--scheduler", "fast"], "--scheduler: 'fast' is not pool, dask or a Dask address such as tcp://127.0.0.1:8786"),
    ],
    ids=["unknown entry", "unknown field", "bad value", "no values", "unknown solver", "same field twice", "jobs", "scheduler"],
)
def test_a_mistake_is_one_message_and_exit_2_and_nothing_is_written(scene, tmp_path, args, message):
    result = pbmsim("sweep", scene, *args, "-o", tmp_path / "out")
    assert result.exit_code == 2
    assert result.stderr == message + "\n"
    assert not (tmp_path / "out").exists()


def test_a_sweep_never_overwrites_logs_or_its_csv_without_force(scene, tmp_path):
    out = tmp_path / "out"
    assert pbmsim("sweep", scene, *SETS, "-o", out, "--quiet").exit_code == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    result = pbmsim("sweep", scene, *SETS, "-o", out)
    assert result.exit_code == 2
    assert result.stderr == f"{out / 'sweep.csv'}: already exists and 4 more; pass --force to overwrite, or choose another -o\n"
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert pbmsim("sweep", scene, *SETS, "-o", out, "--force", "--quiet").exit_code == 0


def test_without_dask_the_scheduler_option_names_the_extra_to_install(scene, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "dask", None)  # import dask.distributed now fails
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    result = pbmsim("sweep", scene, "--scheduler", "dask", "-o", tmp_path / "out")
    assert result.exit_code == 2
    assert result.stderr == "pbmsim sweep --scheduler needs dask.distributed: pip install 'pbmsim[cluster]'\n"


def test_dask_local_and_remote_clusters_give_the_same_bits_as_the_pool(scene, tmp_path, monkeypatch):
    import distributed  # in the test extra, so CI runs this
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "0")  # before the cluster starts: its workers write wall times as 0
    env = {"SOURCE_DATE_EPOCH": "0"}
    assert pbmsim("sweep", scene, *SETS, "-j", "1", "-o", tmp_path / "here", "--quiet", env=env).exit_code == 0
    local = pbmsim("sweep", scene, *SETS, "--scheduler", "dask", "-j", "2", "-o", tmp_path / "local", env=env)
    assert local.exit_code == 0, local.output
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                                  processes=True) as cluster:
        remote = pbmsim("sweep", scene, *SETS, "--scheduler", cluster.scheduler_address, "-o", tmp_path / "remote",
                        env=env)
    assert remote.exit_code == 0, remote.output
    for name in [*LOGS, "sweep.csv"]:
        expected = (tmp_path / "here" / name).read_bytes()
        assert (tmp_path / "local" / name).read_bytes() == expected, name
        assert (tmp_path / "remote" / name).read_bytes() == expected, name


def test_ctrl_c_stops_a_pool_sweep_with_every_started_log_finished_as_interrupted(tmp_path):
    import os
    import signal
    import subprocess
    import time

    scene = tmp_path / "long.yaml"
    scene.write_text(SWING.replace("duration: 1.0", "duration: 100000.0"))
    out = tmp_path / "out"
    process = subprocess.Popen(
        [sys.executable, "-m", "pbmsim", "sweep", scene, "--set", "forces.spring.ks=100,200,300", "-j", "2", "-o", out],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=default_sigint,
    )
    deadline = time.monotonic() + 30
    try:
        # Both workers are running: their logs are started (header and scene written and flushed;
        # an interrupt before that removes a log instead, with nothing simulated to keep).
        while sum(p.stat().st_size > 0 for p in out.glob("*.partial")) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(0.5)
        os.killpg(process.pid, signal.SIGINT)  # Ctrl-C reaches the whole process group
        _, stderr = process.communicate(timeout=60)
    finally:
        try:  # no runaway workers behind a failed test: the whole session goes
            os.killpg(process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert process.returncode == 130 and "sweep interrupted" in stderr and "Traceback" not in stderr
    logs = sorted(out.glob("*.mcap"))
    assert [p.name for p in logs] == ["swing-0_forces.spring.ks=100.mcap", "swing-1_forces.spring.ks=200.mcap"]
    assert all(read_log(p).status == "interrupted" for p in logs)
    assert sorted(p.name for p in out.iterdir()) == ["sweep.csv", *[p.name for p in logs]]
    assert rows(out) == []  # no run finished: the header alone


def test_with_a_reference_each_row_has_its_final_position_error(scene, tmp_path):
    reference = tmp_path / "reference.mcap"
    assert pbmsim("run", scene, "-o", reference, "-q").exit_code == 0  # the scene's own dt, 0.001 s
    result = pbmsim("sweep", scene, "--set", "solver.dt=0.001,0.01", "--reference", reference, "-o", tmp_path / "o", "-q")
    assert result.exit_code == 0, result.output
    same, coarse = rows(tmp_path / "o")
    assert float(same["error_final"]) == 0.0  # the same run as the reference, bit for bit
    assert 0 < float(coarse["error_final"]) < 0.1


def test_an_unreadable_reference_is_one_message_before_anything_runs(scene, tmp_path):
    result = pbmsim("sweep", scene, "--reference", tmp_path / "none.mcap", "-o", tmp_path / "o")
    assert result.exit_code == 2
    assert result.stderr == f"{tmp_path / 'none.mcap'}: no such file; give the path of a log written by `pbmsim run`\n"
    assert not (tmp_path / "o").exists()


def test_every_run_of_a_sweep_takes_the_backend_given_and_a_wrong_one_is_refused_first(scene, tmp_path):
    from pbmsim.log.reader import read_log

    result = pbmsim("sweep", scene, "--set", "solver.dt=0.01,0.005", "--backend", "numpy", "-j", "1", "-o", tmp_path / "o")
    assert result.exit_code == 0, result.output
    assert {read_log(p).run["backend"] for p in (tmp_path / "o").glob("*.mcap")} == {"numpy"}
    wrong = pbmsim("sweep", scene, "--backend", "numpyy", "-o", tmp_path / "w")
    assert wrong.exit_code == 2 and "--backend: unknown backend 'numpyy' (did you mean 'numpy'?)" in wrong.output
    assert not (tmp_path / "w").exists()
