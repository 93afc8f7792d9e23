"""What a frame costs on a small scene: the same run with the default log (diagnostics on, LZ4)
written with no frames but the first and last, every 100 steps, and every step.

The runs go through ``pbmsim.run.pipeline.execute`` into a new log file each time, as
``pbmsim run`` does without its process start-up; interleaved rounds, best of each.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pbmsim
from pbmsim.log.writer import LogWriter
from pbmsim.model.build import build
from pbmsim.run import pipeline

import doc_tables
from perf_runs import SCENES, interleaved_best

#: The small scenes: (file, what it is).
FRAME_SCENES = (("particle_1.yaml", "1 particle, verlet"), ("chain_10.yaml", "10-particle chain, symplectic Euler"))
#: Targets: µs a frame costs above the run without frames; a run written every step against one
#: written every 100 steps.
FRAME_US, EVERY_STEP_RATIO = 20.0, 2.0


def logged(folder: Path, built, every: int | None):
    """A run of ``built`` with the default log, a frame every ``every`` steps (None: only at the
    start and the end); returns the callable and its frame count."""
    chosen, _ = pipeline.settings(built)
    interval = chosen.duration if every is None else every * chosen.dt
    chosen = replace(chosen, interval=interval)
    path = folder / f"frames_{built.scene.spec.name}_{every}.mcap"

    def go():
        path.unlink(missing_ok=True)
        return pipeline.execute(built, chosen, log=LogWriter(path), command=["benchmark"])

    return go, go().frames


def scene_row(folder: Path, name: str, what: str, rounds: int) -> tuple[str, float, float]:
    """One scene's row, its µs per frame and its every-step ratio."""
    built = build(pbmsim.load(SCENES / name))
    runs, frames = {}, {}
    for every in (None, 100, 1):
        runs[every], frames[every] = logged(folder, built, every)
    best = interleaved_best(runs, rounds)
    steps = round(built.scene.spec.duration / built.scene.spec.solver.dt)
    per_frame = (best[1] - best[None]) / (frames[1] - frames[None]) * 1e6
    ratio = best[1] / best[100]
    row = (f"| {what} | {steps:,} | {best[None] * 1e3:.0f} | {best[100] * 1e3:.0f} | {best[1] * 1e3:.0f} "
           f"| {per_frame:.1f} | {ratio:.2f} |")
    return row, per_frame, ratio


def frames_table(folder: Path, quick: bool) -> list[str]:
    rounds = 3 if quick else 9
    lines = ["### What a frame costs on a small scene (default log: diagnostics, LZ4)", "",
             "The same run written with no frames but the first and last, every 100 steps and every step; "
             f"wall time of `pipeline.execute` into a new log, best of {rounds} interleaved rounds. "
             "*per frame*: (every step − no frames) / the frames added.", "",
             "| scene | steps | no frames [ms] | every 100 steps [ms] | every step [ms] | per frame [µs] "
             "| every step / every 100 |", "|---|---|---|---|---|---|---|"]
    costs, ratios = [], []
    for name, what in FRAME_SCENES:
        row, per_frame, ratio = scene_row(folder, name, what, rounds)
        lines.append(row)
        costs.append(per_frame)
        ratios.append(ratio)
    return lines + ["", doc_tables.verdict(f"a frame ≤ {FRAME_US:g} µs above the run without frames",
                                           max(costs) <= FRAME_US, " and ".join(f"{c:.1f} µs" for c in costs)),
                    doc_tables.verdict(f"every step ≤ {EVERY_STEP_RATIO:g}× every 100 steps",
                                       max(ratios) <= EVERY_STEP_RATIO, " and ".join(f"{r:.2f}×" for r in ratios))]


def main(argv: list[str] | None = None) -> None:
    doc_tables.table_main(frames_table, __doc__.splitlines()[0], "3 rounds instead of 9", argv)


if __name__ == "__main__":
    main()
