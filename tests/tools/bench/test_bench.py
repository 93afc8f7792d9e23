"""`pbmsim bench`: the references are truth, the sweep measures what it claims, the CLI is safe.

No assertion here depends on a wall-clock time: timings are noisy, errors and counts are not.
"""

from __future__ import annotations

import csv
import io
import numpy as np
import pytest
from typer.testing import CliRunner

import pbmsim
import pbmsim.cli.bench_commands  # noqa: F401  (registers `bench` on the app)
from pbmsim.tools.bench import closed_forms as C
from pbmsim.tools.bench import problems as P
from pbmsim.tools.bench.report import (CSV_COLUMNS, cost_summary, cost_to_reach, costs_table, csv_text, front_rows,
                                 pareto_front, points_table, text_report)
from pbmsim.tools.bench.sweep import COLUMNS, Row, observed_order, sweep_one
from pbmsim.cli.app import app

SMOOTH_CLOSED_FORMS = ["damped_oscillator", "drag_projectile", "kepler", "sinusoidal_wind"]


def bench(*args):
    """Run ``pbmsim bench`` in-process; a traceback (a non-exit exception) fails the test."""
    result = CliRunner().invoke(app, ["bench", *map(str, args)])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


# --- the references are truth ---------------------------------------------------------------------


@pytest.mark.parametrize("name", SMOOTH_CLOSED_FORMS)
def test_each_closed_form_matches_a_tight_dop853_solve_of_its_own_scene(name):
    problem = P.PROBLEMS[name]
    times = problem.grid()
    assert len(times) == 65 and times[-1] == pytest.approx(problem.duration, abs=1e-12)
    x, v = problem.reference(times)
    x_ivp, v_ivp = P.solve_ivp_reference(problem.build(), times)
    np.testing.assert_allclose(x, x_ivp, rtol=0, atol=1e-9)
    np.testing.assert_allclose(v, v_ivp, rtol=0, atol=1e-9)


def test_the_closed_forms_reproduce_the_numbers_of_hard_cases():
    t = np.array([1.0, 2.0])
    np.testing.assert_allclose(C.projectile_exact(t)[0][:, 0], [[7.869386806, 3.689123719],
                                                                [12.642411177, -1.793178095]], atol=1e-9)
    np.testing.assert_allclose(C.kepler_exact(np.array([1.0]))[0][0, 0], [-0.427967246, 0.863775701], atol=1e-9)
    x, v = C.wind_exact(np.array([1.0, 10.0]))
    np.testing.assert_allclose(x[:, 0, 0], [0.551645719, 1.532662061], atol=1e-9)
    np.testing.assert_allclose(v[:, 0, 0], [1.050838805, -0.202498664], atol=1e-9)
    assert C.oscillator_exact(np.array([0.5]))[0][0, 1, 0] == pytest.approx(1.049275334, abs=1e-9)
    np.testing.assert_allclose(C.impact_times(5), [0.451523641, 1.173961467, 1.751911727,
                                                   2.214271935, 2.584160102], atol=1e-9)


def test_kepler_energy_of_the_exact_orbit_is_constant_minus_one_half():
    times = P.PROBLEMS["kepler"].grid()
    energy = C.kepler_energy(times, *C.kepler_exact(times))
    np.testing.assert_allclose(energy, -0.5, atol=1e-13)


def test_the_bouncing_ball_closed_form_matches_a_fine_rk4_run_with_its_impacts():
    # RK4 is exact for constant acceleration and impacts are found at the exact time, so the
    # piecewise ballistic solution must agree to round-off, impacts included.
    problem = P.PROBLEMS["bouncing_ball"]
    result = pbmsim.simulate(problem.build(), solver="rk4", dt=problem.duration / 2**10)
    x_exact, _ = problem.reference(result.times)
    np.testing.assert_allclose(result.x, x_exact, rtol=0, atol=1e-9)
    assert result.x[:, 0, 1].min() >= -1e-12  # never below the floor


def test_the_stiff_chain_starts_in_its_rest_shape_and_its_reference_matches_a_fine_rk4_run():
    problem = P.PROBLEMS["stiff_chain"]
    system = problem.build().system
    y = system.get_state()
    half = y.size // 2
    at_rest = np.concatenate([y[:half], np.zeros(half)])
    assert np.abs(system.acceleration(0.0, at_rest)).max() < 1e-6  # the static sag, to round-off
    assert system.n_particles == C.CHAIN_N + 2
    times = problem.grid()
    x_ref, _ = problem.reference(times)
    result = pbmsim.simulate(problem.build(), solver="rk4", dt=problem.duration / 2**12)
    np.testing.assert_allclose(result.x, x_ref, rtol=0, atol=1e-9)


# --- the sweep ------------------------------------------------------------------------------------


@pytest.mark.parametrize("solver, nominal", [("euler", 1), ("rk4", 4)])
def test_the_quick_sweep_observes_the_nominal_order_on_the_damped_oscillator(solver, nominal):
    rows = sweep_one(P.PROBLEMS["damped_oscillator"], solver, quick=True)
    assert len(rows) == 3 and all(r.measured for r in rows)
    assert [r.knob for r in rows] == ["dt"] * 3
    assert rows[0].observed_order == pytest.approx(nominal, abs=0.25)
    assert rows[0].steps * 4 == rows[2].steps  # dt halves twice
    assert all(r.nfev == r.steps * {1: 1, 4: 4}[nominal] for r in rows)


def test_final_time_error_hides_symplectic_euler_first_order_on_kepler_but_l2_does_not():
    # HARD_CASES §4 pitfall 1: one full period averages the first-order error away at the end.
    rows = sweep_one(P.PROBLEMS["kepler"], "symplectic_euler", quick=True)
    assert rows[0].observed_order == pytest.approx(1.0, abs=0.25)
    assert rows[0].observed_order_final == pytest.approx(2.0, abs=0.25)


STIFF_SPRING = C.scene_text("stiff_spring", """
    particles:
      - {name: nail, x: [0, 0], fixed: true}
      - {name: bob, x: [1.1, 0], mass: 1}
    forces:
      - {type: spring, a: bob, b: nail, ks: 1000000.0, rest: 1.0}
    """, duration=1.0)


def stiff_spring_exact(t):
    """x = 1 + 0.1 cos(1000 t) along x (S8, undamped)."""
    zero = np.zeros_like(t)
    bob_x = np.stack([1 + 0.1 * np.cos(1000 * t), zero], axis=-1)[:, None]
    bob_v = np.stack([-100 * np.sin(1000 * t), zero], axis=-1)[:, None]
    nail = np.zeros((len(t), 1, 2))
    return np.concatenate([nail, bob_x], axis=1), np.concatenate([nail, bob_v], axis=1)


def test_blowups_become_rows_with_their_work_never_missing_points():
    # RK4 is stable for hω ≤ 2√2: dt = 2^-3 … 2^-9 (hω = 125 … 1.95) blow up or not by that rule.
    problem = P.Problem("stiff_spring", "S8 stiff spring", 1.0, lambda: STIFF_SPRING, stiff_spring_exact,
                        k_range=(3, 11))
    rows = sweep_one(problem, "rk4", repeats=1)
    assert [r.value for r in rows] == [2.0**-k for k in range(3, 12)]
    blowups = [r for r in rows if r.note == "blowup"]
    assert [r.value for r in blowups] == [2.0**-k for k in range(3, 9)]
    assert all(r.steps and r.nfev and r.err_l2 is None and r.observed_order is None for r in blowups)
    assert not any(r.measured for r in blowups)
    measured = [r for r in rows if r.measured]
    assert len(measured) == 3 and all(r.observed_order is not None for r in measured)


def test_an_adaptive_solver_is_skipped_with_a_note_while_simulate_takes_no_rtol(monkeypatch):
    from pbmsim.tools.bench import sweep as S
    from pbmsim.solvers import BY_NAME, SOLVERS, Method

    class FakeAdaptive:
        name, order, adaptive = "fake_adaptive", 5, True

    monkeypatch.setitem(BY_NAME, "fake_adaptive", Method("fake_adaptive", "adaptive", 5, False, __name__, "FakeAdaptive"))
    monkeypatch.setitem(SOLVERS, "fake_adaptive", FakeAdaptive)
    monkeypatch.setattr(S, "simulate_accepts_tolerances", lambda: False)
    rows = sweep_one(P.PROBLEMS["damped_oscillator"], "fake_adaptive", quick=True)
    assert len(rows) == 1 and rows[0].knob == "rtol"
    assert rows[0].note.startswith("skipped:") and "rtol" in rows[0].note


def test_points_over_the_step_cap_are_skipped_rows():
    rows = sweep_one(P.PROBLEMS["drag_projectile"], "euler", quick=True, max_steps=1024)
    assert [r.note.startswith("skipped:") for r in rows] == [False, False, True]  # 512, 1024, 2048 steps
    assert rows[0].observed_order == pytest.approx(1.0, abs=0.25)  # from the two that ran


def test_the_observed_order_leaves_out_points_below_the_error_floor():
    knobs = [2.0**-k for k in range(6, 12)]
    errors = [16.0**-k for k in range(6, 10)] + [1e-16, 1e-16]  # two points at round-off
    assert observed_order(knobs, errors, floor=1e-12) == pytest.approx(4.0)
    assert observed_order(knobs[:1], errors[:1], floor=0.0) is None


# --- the report -----------------------------------------------------------------------------------


def point(value, nfev, err, seconds, note=""):
    return Row("p", "s", "dt", value, steps=nfev, nfev=nfev, time_min_s=seconds, time_median_s=seconds,
               err_final=err, err_l2=err, err_max=err, note=note)


def test_cost_to_reach_interpolates_log_log_between_points_and_says_when_not_reached():
    rows = [point(0.1, 100, 1e-2, 0.01), point(0.05, 200, 1e-4, 0.02), point(0.025, 400, 1e-6, 0.04)]
    qualifier, seconds, nfev = cost_to_reach(rows, 1e-3)
    assert qualifier == "" and nfev == pytest.approx(100 * 2**0.5) and seconds == pytest.approx(0.01 * 2**0.5)
    assert cost_to_reach(rows, 1e-2)[0] == "<="
    assert cost_to_reach(rows, 1e-9) is None
    # a blow-up is not the cheapest point that ran
    blown = [point(0.2, 10, None, None, note="blowup")] + rows
    assert cost_to_reach(blown, 1e-2) == ("<=", 0.01, 100.0)


def test_the_csv_has_the_documented_columns_in_order():
    documented = ["problem", "solver", "knob", "value", "steps", "nfev", "time_min_s", "time_median_s",
                  "err_final", "err_l2", "err_max", "observed_order", "note"]
    assert COLUMNS[:13] == documented
    assert COLUMNS[13:] == ["observed_order_final", "energy_err"]
    assert CSV_COLUMNS == [*COLUMNS, "pareto"]
    rows = [point(0.1, 100, 1e-2, 0.01), point(0.05, 200, None, None, note="blowup")]
    table = list(csv.reader(io.StringIO(csv_text(rows))))
    assert table[0] == CSV_COLUMNS
    assert table[1][:4] == ["p", "s", "dt", "0.1"] and float(table[1][9]) == 1e-2
    assert table[2][COLUMNS.index("err_l2")] == "" and table[2][COLUMNS.index("note")] == "blowup"
    assert [r[-1] for r in table[1:]] == ["yes", ""]


def test_the_text_report_records_machine_and_versions():
    env = {"machine": "x86_64", "python": "3.11", "numpy": "2", "scipy": "1"}
    text = text_report([point(0.1, 100, 1e-2, 0.01)], env)
    for key in env:
        assert f"{key}: " in text
    assert "cost to reach L2 error 1e-3 | 1e-6" in text


# --- the Pareto front ------------------------------------------------------------------------------


def at(solver, seconds, err, *, problem="p", note="", nfev=100):
    """A row of ``problem`` with the given time [s] and L2 error [m]."""
    return Row(problem, solver, "dt", 0.1, steps=nfev, nfev=nfev, time_min_s=seconds, time_median_s=seconds,
               err_final=err, err_l2=err, err_max=err, note=note)


def test_the_pareto_front_keeps_exactly_the_points_no_other_point_beats_in_both_time_and_error():
    rows = [
        at("a", 1.0, 1e-2),    # on: nothing is both faster and more accurate
        at("b", 2.0, 1e-4),    # on
        at("b", 3.0, 1e-3),    # off: b at 2 s is faster and more accurate
        at("c", 0.5, 1e-1),    # on: the fastest
        at("c", 4.0, 1e-6),    # on: the most accurate
        at("a", 1.5, 1e-2),    # off: a at 1 s has the same error, faster
        at("c", 2.0, 1e-3),    # off: b at 2 s has the same time, more accurate
    ]
    assert pareto_front(rows) == [True, True, False, True, True, False, False]
    # fastest first, then the rest of the front towards accuracy
    assert [(r.solver, r.time_min_s) for r in front_rows(rows)] == [("c", 0.5), ("a", 1.0), ("b", 2.0), ("c", 4.0)]


def test_points_equal_in_both_time_and_error_are_on_the_front_together():
    rows = [at("a", 1.0, 1e-3), at("b", 1.0, 1e-3), at("c", 1.0, 1e-2), at("d", 2.0, 1e-3)]
    assert pareto_front(rows) == [True, True, False, False]


def test_blowups_skipped_and_untimed_rows_are_never_on_the_front_and_dominate_nothing():
    rows = [
        at("a", 1.0, 1e-3),
        # impossible numbers on purpose: were they counted, they would beat every point
        at("b", 1e-6, 1e-20, note="blowup"),
        at("b", 1e-6, 1e-20, note="skipped: 300000 steps > cap 200000"),
        at("b", 1e-6, 1e-20, note="unsupported: walls"),
        Row("p", "b", "dt", 0.05, steps=10, nfev=10, note="blowup"),  # a real blow-up: no time, no error
        at("c", 2.0, 1e-5, note="timed once"),  # a measured point with a note is still a point
    ]
    assert pareto_front(rows) == [True, False, False, False, False, True]


def test_the_front_is_taken_per_problem():
    rows = [at("a", 1.0, 1e-3, problem="p"), at("a", 2.0, 1e-2, problem="q"), at("b", 0.5, 1e-4, problem="p")]
    assert pareto_front(rows) == [False, True, True]


def test_pareto_points_are_marked_in_the_csv_and_the_text_and_markdown_tables():
    rows = [at("a", 1.0, 1e-2), at("a", 3.0, 1e-3), at("b", 2.0, 1e-4)]
    table = list(csv.DictReader(io.StringIO(csv_text(rows))))
    assert [r["pareto"] for r in table] == ["yes", "", "yes"]
    for markdown in (False, True):
        text = points_table(rows, markdown=markdown)
        lines = text.splitlines()[2:]
        header = [c.strip() for c in text.splitlines()[0].strip("| ").split("|" if markdown else "  ") if c.strip()]
        assert "pareto" in header
        assert ["*" in line for line in lines] == [True, False, True]


def test_the_cost_summary_marks_the_cheapest_solver_per_target_by_time_and_by_evaluations():
    # fast needs more evaluations than thrifty (say, an implicit method's linear solves cost time)
    rows = [at("fast", 0.01, 1e-4, nfev=300), at("thrifty", 0.03, 1e-4, nfev=200), at("slow", 0.05, 1e-4, nfev=900),
            at("coarse", 0.001, 1e-2, nfev=10), at("coarse", 0.002, 1e-5, nfev=20), at("coarse", 0.004, 1e-7, nfev=40)]
    markdown = costs_table(rows, markdown=True).splitlines()
    fast, thrifty, slow, coarse = (line.split(" | ") for line in markdown[2:])
    # target 1e-3: coarse is interpolated between 1e-2 and 1e-5, cheapest in both
    assert coarse[2].endswith(" *") and coarse[3].endswith(" *")
    assert not any(cell.endswith("*") for cell in fast[2:4] + thrifty[2:4] + slow[2:4])
    # target 1e-6: only coarse reaches it
    assert coarse[4].endswith(" *") and coarse[5].rstrip(" |").endswith(" *")
    assert fast[4] == "not reached"
    plain = cost_summary(rows).splitlines()
    assert '"*" = cheapest' in plain[0]
    assert plain[1].count("*") == 0 and plain[4].count("*") == 4
    # without coarse, fast is cheapest by time and thrifty by evaluations
    text = cost_summary(rows[:3]).splitlines()
    assert "ms*" in text[1] and "fe*" not in text[1]
    assert "fe*" in text[2] and "ms*" not in text[2]
    assert "*" not in text[3]


def test_tied_cheapest_solvers_are_all_marked():
    rows = [at("a", 0.01, 1e-7, nfev=100), at("b", 0.01, 1e-7, nfev=100)]
    lines = cost_summary(rows).splitlines()[1:]
    assert all(line.count("*") == 4 for line in lines)


def test_the_text_report_has_the_pareto_front_section():
    rows = [at("a", 1.0, 1e-2), at("a", 3.0, 1e-3), at("b", 2.0, 1e-4)]
    text = text_report(rows, {"machine": "x"})
    assert "Pareto front" in text
    section = text.split("Pareto front (")[1].split("Observed order")[0]
    assert section.count("\np ") == 2  # the two front points, one line each


# --- adaptive sweeps --------------------------------------------------------------------------------


def test_an_adaptive_sweep_runs_at_the_given_rtols_and_stays_within_tolerance_scaling():
    rows = sweep_one(P.PROBLEMS["damped_oscillator"], "dop853", rtols=(1e-4, 1e-8), repeats=1)
    assert [(r.knob, r.value) for r in rows] == [("rtol", 1e-4), ("rtol", 1e-8)]
    assert all(r.measured and r.nfev > 0 for r in rows)
    assert rows[1].err_l2 < rows[0].err_l2 / 100 and rows[1].nfev > rows[0].nfev


def test_the_point_budget_skips_points_predicted_to_be_too_slow():
    rows = sweep_one(P.PROBLEMS["damped_oscillator"], "euler", quick=True, point_budget_s=0.0)
    assert rows[0].measured
    assert all(r.note.startswith("skipped: predicted") for r in rows[1:])


# --- the command ----------------------------------------------------------------------------------


def test_unknown_problem_and_solver_exit_2_with_did_you_mean_and_no_traceback():
    result = bench("--problem", "kepelr", "--solver", "verlett")
    assert result.exit_code == 2
    assert "unknown problem 'kepelr' (did you mean 'kepler'?)" in result.output
    assert "unknown solver 'verlett' (did you mean 'verlet'?)" in result.output
    assert "Traceback" not in result.output


def test_bench_never_overwrites_an_existing_csv_without_force(tmp_path):
    out = tmp_path / "points.csv"
    out.write_text("keep me\n")
    result = bench("--problem", "damped_oscillator", "--solver", "euler", "--quick", "--csv", out)
    assert result.exit_code == 2 and "--force" in result.output
    assert out.read_text() == "keep me\n"
    result = bench("--problem", "damped_oscillator", "--solver", "euler", "--quick", "--csv", out, "--force")
    assert result.exit_code == 0
    assert out.read_text().splitlines()[0] == ",".join(CSV_COLUMNS)


def test_quick_bench_writes_every_point_and_prints_orders_and_costs(tmp_path):
    out = tmp_path / "quick.csv"
    result = bench("--problem", "damped_oscillator", "--problem", "drag_projectile",
                   "--solver", "rk4", "--solver", "verlet", "--quick", "--csv", out)
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 2 * 2 * 3
    assert {r["problem"] for r in rows} == {"damped_oscillator", "drag_projectile"}
    assert all(r["note"] == "" and float(r["nfev"]) > 0 for r in rows)
    for heading in ("Environment", "numpy: ", "Observed order", "cost to reach L2 error"):
        assert heading in result.output


SCENE = C.scene_text("thrown", """
    particles:
      - {name: ball, x: [0, 0], v: [10, 10], mass: 1}
    forces:
      - {type: gravity}
      - {type: drag, k: 0.5}
    """, duration=2.0)


def test_a_user_scene_is_benchmarked_against_a_dop853_reference_of_itself(tmp_path):
    scene = tmp_path / "thrown.yaml"
    scene.write_text(SCENE)
    out = tmp_path / "thrown.csv"
    result = bench(scene, "--solver", "midpoint", "--quick", "--csv", out)
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader(out.open()))
    assert [r["problem"] for r in rows] == ["thrown"] * 3
    # the same physics as the drag_projectile closed form: errors agree with it
    closed = sweep_one(P.PROBLEMS["drag_projectile"], "midpoint", quick=True)
    for row, truth in zip(rows, closed):
        assert float(row["err_l2"]) == pytest.approx(truth.err_l2, rel=1e-6)
    assert float(rows[0]["observed_order"]) == pytest.approx(2.0, abs=0.25)


def test_a_scene_with_walls_is_refused_with_a_reason(tmp_path):
    scene = tmp_path / "ball.yaml"
    scene.write_text(P.PROBLEMS["bouncing_ball"].text)
    result = bench(scene, "--quick")
    assert result.exit_code == 2
    assert "walls" in result.output and "bouncing_ball" in result.output
    assert "Traceback" not in result.output


def test_a_broken_scene_is_reported_at_its_position(tmp_path):
    scene = tmp_path / "bad.yaml"
    scene.write_text(SCENE.replace("k: 0.5", "k: fast"))
    result = bench(scene, "--quick")
    assert result.exit_code == 2
    assert f"{scene}:" in result.output and "Traceback" not in result.output
