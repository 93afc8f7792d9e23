"""Golden-log checks: run a scene, compare its frames with a committed log of the same scene.

The golden log of ``<dir>/<stem>.yaml`` is ``<dir>/golden/<stem>.mcap`` (``scenes/golden/`` for
the example scenes), or ``<golden dir>/<stem>.mcap`` when a directory is given. The fresh run is
written to a temporary directory, never next to the golden, and compared with the same code as
``pbmsim diff`` (fresh run = a, golden = b): bit for bit first; when bits differ, the report says
how the platforms of the two runs differ (their fingerprints), and a scene that declares
``check: {atol, rtol}`` still matches within those tolerances.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from pbmsim.errors import LogError, Position, SimulationFailure
from pbmsim.tools.diff import Comparison, compare
from pbmsim.tools.diff_report import format_lines, tolerance_text
from pbmsim.log.frames import time_range
from pbmsim.tools.provenance import platform_notes
from pbmsim.log.reader import Log, read_log
from pbmsim.log.untrusted import plain

#: Outcomes of checking one scene; the first three are from a check, the last three from --update.
MATCH, DIFFER, MISSING, CREATED, CHANGED, UNCHANGED = "match", "differ", "missing", "created", "changed", "unchanged"
LABELS = ("run", "golden")


@dataclass
class SceneCheck:
    """What checking (or updating) the golden log of one scene found."""

    scene: Path
    golden: Path
    outcome: str
    comparison: Comparison | None = None
    atol: float = 0.0
    rtol: float = 0.0
    #: Whether every frame matched bit for bit (a match within tolerance has False).
    bitwise: bool = True
    #: When bits differ: how the golden's platform and this one differ, and what of the runs is
    #: not bit-portable (one line each).
    notes: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return self.outcome in (MATCH, CREATED, CHANGED, UNCHANGED)


def golden_path(scene: Path, golden_dir: Path | None = None) -> Path:
    """Where the golden log of ``scene`` lives (see the module docstring)."""
    directory = golden_dir if golden_dir is not None else scene.parent / "golden"
    return directory / f"{scene.stem}.mcap"


def default_scenes(root: Path) -> list[Path]:
    """Every ``scenes/*.yaml`` under ``root``, sorted."""
    return sorted((root / "scenes").glob("*.yaml"))


def run_to_log(built, path: Path, *, command: list[str], backend: str | None = None) -> Path:
    """Run a built scene with its own settings and write a complete log at ``path``. Chunks end
    by size only (no wall-time flushes), so the container does not depend on machine speed. A
    run that fails (non-finite state) is logged as failed, just as ``pbmsim run`` keeps it."""
    from pbmsim.log.writer import LogWriter
    from pbmsim.run import pipeline

    settings, _ = pipeline.settings(built, pipeline.Overrides(backend=backend))
    try:
        with LogWriter(path, force=True, flush_seconds=math.inf) as writer:  # a stop before the log starts: no partial
            pipeline.execute(built, settings, log=writer, command=command)
    except SimulationFailure:
        pass
    return path


def check_scene(scene: Path, *, golden_dir: Path | None = None, update: bool = False,
                backend: str | None = None) -> SceneCheck:
    """Run ``scene`` (on ``backend``, the scene's own by default) and compare it with its golden
    log; with ``update``, (re)write the golden instead unless no frame differs bitwise. Raises SceneError for a bad scene and LogError for
    an unreadable golden (without ``update``) or one that cannot be written."""
    from pbmsim.model.build import build
    from pbmsim.scene.scene_file import load_scene

    built = build(load_scene(scene))
    tolerances = built.scene.spec.check
    golden = golden_path(scene, golden_dir)
    # The command is recorded in the log; the file name alone keeps machine paths out of goldens.
    command = ["pbmsim", "check", *(["--update"] if update else []), scene.name]
    with tempfile.TemporaryDirectory(prefix="pbmsim-check-") as tmp:
        fresh_path = run_to_log(built, Path(tmp) / f"{scene.stem}.mcap", command=command, backend=backend)
        fresh = read_log(fresh_path)
        existing = _read_golden(golden, update)
        if update:
            outcome = _update(fresh_path, fresh, existing, golden)
            return SceneCheck(scene, golden, outcome)
        if existing is None:
            return SceneCheck(scene, golden, MISSING, atol=tolerances.atol, rtol=tolerances.rtol)
        return _compare(scene, golden, fresh, existing, tolerances.atol, tolerances.rtol)


def _compare(scene: Path, golden: Path, fresh: Log, existing: Log, atol: float, rtol: float) -> SceneCheck:
    """Bits first; when they differ, the platforms' differences and the scene's tolerances."""
    comparison = compare(fresh, existing)
    if comparison.equal and comparison.same_frame_times:
        return SceneCheck(scene, golden, MATCH, comparison)
    notes = platform_notes(existing.run, fresh.run, labels=("golden", "run"))
    if atol or rtol:
        comparison = compare(fresh, existing, atol=atol, rtol=rtol)
    outcome = MATCH if comparison.equal and comparison.same_frame_times else DIFFER
    return SceneCheck(scene, golden, outcome, comparison, atol, rtol, bitwise=False, notes=tuple(notes))


def _read_golden(golden: Path, update: bool) -> Log | None:
    """The golden log; None if there is none (or, when updating, if it is unreadable anyway)."""
    if not golden.exists():
        return None
    try:
        return read_log(golden)
    except LogError:
        if update:
            return None  # replaced by the fresh run below
        raise


def _update(fresh_path: Path, fresh: Log, existing: Log | None, golden: Path) -> str:
    if existing is not None:
        try:
            same = compare(fresh, existing)
        except LogError:  # frames that do not fit the golden's own layouts or times
            same = None  # a golden that cannot be compared is replaced, as an unreadable one is
        if same is not None and same.equal and same.same_frame_times:
            return UNCHANGED  # leave the file alone: no churn in the repository
    created = not golden.exists()  # an unreadable golden is replaced: changed, not created
    _install(fresh_path, golden)
    return CREATED if created else CHANGED


def _install(source: Path, golden: Path) -> None:
    """Copy ``source`` to ``golden`` atomically: a temporary file in the golden's own directory
    (so that the rename cannot cross file systems), fsynced, then os.replace."""
    try:
        golden.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=golden.parent, prefix=f".{golden.name}.", suffix=".tmp")
    except OSError as exc:
        raise LogError.at(Position(str(golden)), f"cannot write the golden log ({exc.strerror}); check the directory") from None
    try:
        with os.fdopen(fd, "wb") as out:
            out.write(source.read_bytes())
            out.flush()
            os.fsync(out.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes it private; goldens are shared files
        os.replace(tmp, golden)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise LogError.at(Position(str(golden)), f"cannot write the golden log ({exc.strerror})") from None


def format_check(c: SceneCheck) -> str:
    """One line per scene, followed by the diff report (indented) when it differs."""
    scene, golden = plain(c.scene), plain(c.golden)
    head = f"{scene}: {c.outcome}"
    if c.outcome == MISSING:
        return f"{scene}: no golden log at {golden}; run `pbmsim check --update {scene}` to create it\n"
    if c.outcome in (CREATED, CHANGED, UNCHANGED):
        return f"{head} {golden}\n"
    cmp = c.comparison
    assert cmp is not None
    notes = [f"  {note}" for note in c.notes]
    if c.outcome == MATCH:
        if c.bitwise:
            return f"{head} ({cmp.common} frames, bit-identical)\n"
        return "\n".join([f"{head} ({cmp.common} frames, within {tolerance_text(c.atol, c.rtol)}; the bits differ)",
                          *notes]) + "\n"
    lines = [f"{head} from {golden} (tolerance: {tolerance_text(c.atol, c.rtol)})", *notes]
    if not cmp.same_frame_times and not cmp.particles_differ:
        lines.append(
            f"  the frame times differ: run {time_range(cmp.a.times)} ({cmp.a.frames} frames), "
            f"golden {time_range(cmp.b.times)} ({cmp.b.frames} frames)"
        )
    lines += [f"  {line}" for line in format_lines(cmp, LABELS)]
    return "\n".join(lines) + "\n"


def summary_line(checks: list[SceneCheck], *, update: bool) -> str:
    """``N scenes: K match, M differ`` (``… J missing`` if any), or for --update the counts of
    created, changed and unchanged goldens."""
    n = len(checks)
    count = {o: sum(1 for c in checks if c.outcome == o) for o in (MATCH, DIFFER, MISSING, CREATED, CHANGED, UNCHANGED)}
    noun = f"{n} scene{'s' if n != 1 else ''}"
    if update:
        return f"{noun}: {count[CREATED]} created, {count[CHANGED]} changed, {count[UNCHANGED]} unchanged"
    line = f"{noun}: {count[MATCH]} match, {count[DIFFER]} differ"
    return line + (f", {count[MISSING]} missing" if count[MISSING] else "")
