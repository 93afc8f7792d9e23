"""What every fuzzed scene must do: be refused with clear, positioned messages, or build and
run briefly; within time limits, under one of two hypothesis profiles (see test_fuzz.py)."""

from __future__ import annotations

import os
import re
import signal
from contextlib import contextmanager
from datetime import timedelta

from hypothesis import HealthCheck, settings
from hypothesis.control import currently_in_test_context, event as _event

import pbmsim
from pbmsim.model.build import build
from pbmsim.errors import SceneError, SimulationFailure
from pbmsim.scene.scene_file import parse_scene

FUZZ = os.environ.get("PBMSIM_FUZZ") == "1"
_COMMON = dict(
    database=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)
settings.register_profile("ci", max_examples=43, derandomize=True, deadline=timedelta(seconds=10), **_COMMON)
settings.register_profile(
    "fuzz", max_examples=int(os.environ.get("PBMSIM_FUZZ_EXAMPLES", "2000")), derandomize=False,
    deadline=timedelta(seconds=10), **_COMMON,
)
#: Applied per test (not loaded globally, so the rest of the suite keeps its own settings).
PROFILE = settings.get_profile("fuzz" if FUZZ else "ci")

#: A hang guard, not a timing: loading and building one mutant that takes longer is stuck (a
#: hang or a huge allocation shows up as a failure, with the place it was stuck at). It takes well
#: under a second; the margin is for a loaded machine running the suite on both cores.
TIME_LIMIT = 2.0 if FUZZ else 30.0
#: The very short run of a mutant that builds must end in success or SimulationFailure. Absurd
#: but valid values can make it slow (walls hit at 1e66 m/s take the collision stepper's
#: sub-steps until its bound trips), hence the fixed-step limit. An explicit adaptive
#: method (rk45, dop853) on a mutant made absurdly stiff (kd: 3.6e20) takes steps of 1e-23 s: the
#: step guard (the limit adaptive_steps) stops a hopeless one at once, but one that is merely
#: slow may take its 50,000 steps per frame: after its limit such a run is counted as
#: "stalled", not failed.
RUN_LIMIT = 60.0
ADAPTIVE_RUN_LIMIT = 5.0
#: A message a person can read: one line, not a dump.
MAX_MESSAGE = 1000


class TimeLimit(Exception):
    pass


@contextmanager
def time_limit(seconds: float):
    """Fail a mutant that takes too long, with a traceback of where it was stuck."""
    if not hasattr(signal, "setitimer"):
        yield
        return

    def expired(signum, frame):
        raise TimeLimit(f"took more than {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def assert_clear(error: SceneError, text: str | None) -> None:
    """Every problem is positioned (line >= 1, inside the file) and worded for a person."""
    assert error.problems, "a SceneError without problems"
    lines = (len(re.findall(r"\r\n|\r|\n", text)) + 2) if text is not None else None
    for problem in error.problems:
        where = problem.position
        assert where.line >= 1 and where.col >= 1, f"unpositioned problem: {problem}"
        if lines is not None:
            assert where.line <= lines, f"position past the end of the file: {problem}"
        message = problem.message
        assert isinstance(message, str) and message.strip(), f"empty message at {where}"
        assert "\n" not in message, f"a message over several lines: {message!r}"
        assert len(message) <= MAX_MESSAGE, f"a message of {len(message)} characters: {message[:200]}…"
        assert "Traceback" not in message and "Error(" not in message, message


def _short_duration(built) -> float:
    """A very short run: 0.01 s at most, and at most about 20 steps and 20 frames."""
    spec = built.scene.spec
    bounds = [0.01, spec.duration, 20 * spec.output.interval]
    bounds += [20 * h for h in (spec.solver.dt, spec.solver.max_step) if h is not None]
    return min(bounds)


def event(outcome: str) -> None:
    """Count outcomes (see them with --hypothesis-show-statistics), inside hypothesis tests."""
    if currently_in_test_context():
        _event(outcome)


def check_scene(text: str | None = None, *, data: bytes | None = None) -> str:
    """Load, build and briefly run one mutant; return 'refused', 'failed', 'stalled' or 'ran'."""
    from pbmsim.solvers import ADAPTIVE

    with time_limit(TIME_LIMIT):
        try:
            scene = pbmsim.loads(text, file="fuzz.yaml") if data is None else parse_scene(data, "fuzz.yaml")
            built = build(scene)
        except SceneError as error:
            assert_clear(error, text)
            event("refused")
            return "refused"
    adaptive = built.scene.spec.solver.method in ADAPTIVE
    try:
        with time_limit(ADAPTIVE_RUN_LIMIT if adaptive else RUN_LIMIT):
            pbmsim.simulate(built, duration=_short_duration(built))
    except SimulationFailure:
        event("built; the run failed")
        return "failed"
    except TimeLimit:
        if not adaptive:
            raise
        event("built; an adaptive run stalled")
        return "stalled"
    event("built and ran")
    return "ran"
