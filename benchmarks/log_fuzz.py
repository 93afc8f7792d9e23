"""Fuzzes the log reader: mutated logs through every log-reading command, in-process.

    python benchmarks/log_fuzz.py                  # 5000 cases, seed 0 (about ten minutes)
    python benchmarks/log_fuzz.py --cases 500 --seed 3

A few small logs are written with ``pbmsim run`` (scenes with groups, nailed particles, events
and created particles), one of them also split into several chunks and one cut after its last
chunk as a killed run leaves it. Each case mutates one of them (benchmarks/log_mutations.py:
cut, flipped bits, rewritten record lengths, spliced bytes, or records re-emitted with valid
CRCs after editing messages, metadata, the scene attachment, chunks and chunk indexes) and runs
``read_log``, the arrays of ``pbmsim.read_log``, ``pbmsim replay``, ``pbmsim diff`` against the
original and the comparison of ``pbmsim check``; every 20th case ``plot`` too, every 100th
``replay --verify``. Each command has a wall-time guard (``--seconds``, a hang if it goes off).
Printed: a table of outcomes by the exit code of ``replay``, tracebacks (0 expected), hangs (0
expected), the slowest case and the peak resident size of the process (≤ 256 MiB expected).
Exits 1 if a traceback or a hang was seen.
"""

from __future__ import annotations

import argparse
import random
import resource
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import log_mutations as lm  # noqa: E402
import mcap_model as mm  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SCENES = ["resting_ball", "pendulum_detached", "rain_on_springs", "hanging_chain"]


def base_logs(folder: Path, *, golden: bool = False) -> list[tuple[str, Path, mm.Model | None]]:
    """(name, path, model or None for a killed run) of the logs the cases mutate: written by
    ``pbmsim run``, or (``golden``, faster) copies of the scenes' golden logs."""
    out = []
    for name in SCENES:
        path = folder / f"{name}.mcap"
        if golden:
            path.write_bytes((REPO / "scenes" / "golden" / f"{name}.mcap").read_bytes())
        else:
            subprocess.run([sys.executable, "-m", "pbmsim", "run", str(REPO / "scenes" / f"{name}.yaml"), "-o",
                            str(path), "-q", "--force"], check=True, capture_output=True, timeout=300)
        out.append((name, path, mm.parse(path.read_bytes())))
    name, path, model = out[2]
    chunked = folder / f"{name}-chunked.mcap"
    chunked.write_bytes(mm.emit(mm.split(model, 6)))
    out.append((f"{name}-chunked", chunked, mm.parse(chunked.read_bytes())))
    # A killed run: the data section up to its last chunk, no DataEnd, summary or footer.
    data = chunked.read_bytes()
    ends = [pos + 9 + len(body) for op, body, pos in mm.records(data, 8, len(data)) if op == mm.CHUNK]
    killed = folder / f"{name}-killed.mcap.partial"
    killed.write_bytes(data[: ends[-2]])
    out.append((f"{name}-killed", killed, None))
    return out


def fuzz(cases: int, seed: int, seconds: float, folder: Path, *, quiet: bool = False, golden: bool = False,
         every_plot: int = 20, every_verify: int = 100) -> dict:
    """Run ``cases`` mutated logs; the counts, failures and peaks as a dict (see ``table``)."""
    bases = base_logs(folder, golden=golden)
    models = [m for _, _, m in bases if m is not None]
    rng = random.Random(seed)
    case_path = folder / "case.mcap"
    codes: Counter = Counter()
    families: Counter = Counter()
    tracebacks: list[str] = []
    hangs: list[str] = []
    slowest = (0.0, "")
    for k in range(cases):
        name, original, model = rng.choice(bases)
        if model is None:  # a killed run: only the raw mutations apply
            family, data = "truncate", original.read_bytes()
            data = data[: rng.randrange(len(data) + 1)] if rng.random() < 0.5 else _flip(rng, data)
        else:
            family, data = lm.mutate(rng, original.read_bytes(), model, rng.choice(models))
        case_path.write_bytes(data)
        outcome = lm.run_case(case_path, original, family, seconds=seconds, verify=k % every_verify == 0,
                               plot=k % every_plot == 0)
        codes[outcome.code] += 1
        families[family] += 1
        where = f"case {k} (seed {seed}, {family} of {name})"
        if outcome.tracebacks:
            tracebacks.append(f"{where}: {outcome.tracebacks[0]}")
            (folder / f"traceback-{k}.mcap").write_bytes(data)
        if outcome.hang:
            hangs.append(f"{where}: {outcome.hang}")
            (folder / f"hang-{k}.mcap").write_bytes(data)
        slowest = max(slowest, (outcome.seconds, where))
        if not quiet and k % 500 == 0:
            print(f"… {k} cases, {len(tracebacks)} tracebacks, {len(hangs)} hangs, peak {peak_mib():.0f} MiB", flush=True)
    return {"cases": cases, "codes": codes, "families": families, "tracebacks": tracebacks, "hangs": hangs,
            "slowest": slowest, "peak_mib": peak_mib()}


def _flip(rng: random.Random, data: bytes) -> bytes:
    out = bytearray(data)
    out[rng.randrange(len(out))] ^= 1 << rng.randrange(8)
    return bytes(out)


def peak_mib() -> float:
    """Peak resident size of this process [MiB] (ru_maxrss is in KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def table(r: dict) -> str:
    rows = [("cases", str(r["cases"]))]
    rows += [(f"replay exit {code}", str(n)) for code, n in sorted(r["codes"].items())]
    rows += [(f"family {f}", str(n)) for f, n in sorted(r["families"].items())]
    rows += [("tracebacks", str(len(r["tracebacks"]))), ("hangs", str(len(r["hangs"]))),
             ("max seconds per case", f"{r['slowest'][0]:.2f} ({r['slowest'][1]})"),
             ("peak RSS MiB", f"{r['peak_mib']:.0f}")]
    return "| outcome | count |\n|---|---|\n" + "".join(f"| {a} | {b} |\n" for a, b in rows)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=5000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--seconds", type=float, default=5.0, help="wall-time guard per command [s]")
    parser.add_argument("--keep", type=Path, help="work in this folder and keep the failing cases there")
    args = parser.parse_args()
    if args.keep:
        args.keep.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="pbmsim-log-fuzz-") as tmp:
        result = fuzz(args.cases, args.seed, args.seconds, args.keep or Path(tmp))
        print(table(result))
        for line in result["tracebacks"][:20] + result["hangs"][:20]:
            print(line)
    return 1 if result["tracebacks"] or result["hangs"] else 0


if __name__ == "__main__":
    sys.exit(main())
