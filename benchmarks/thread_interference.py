"""How much other work on the machine slows a numpy cloth run: a busy second process (CRC32 or
LZ4 in a loop), and a thread in the same process compressing without pause (LZ4, zstd), as a
background log writer would. Backs two claims of docs/performance.md: the run loop and the
diagnostics use no BLAS (whose threads stall when the other core is busy), and a background
writer on a 2-core machine competes with the run it would relieve.

    python benchmarks/thread_interference.py    # about a minute; prints a Markdown table
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from dataclasses import replace

import lz4.frame
import zstandard

import pbmsim
from pbmsim.model.build import build
from pbmsim.run.loop import RunSettings, run

sys.path.insert(0, os.path.dirname(__file__))
from performance import cloth_text  # noqa: E402

BUSY_PROCESS = "import zlib, os\ndata = os.urandom(1 << 22)\nwhile True:\n    zlib.crc32(data)\n"
LZ4_PROCESS = "import lz4.frame, os\ndata = os.urandom(1 << 20) * 4\nwhile True:\n    lz4.frame.compress(data)\n"


def run_seconds(built, settings, repeats: int = 3) -> float:
    run(built, settings)  # warm-up
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        run(built, settings)
        best = min(best, time.perf_counter() - started)
    return best


def with_thread(work, measure) -> float:
    stop = threading.Event()
    data = os.urandom(1 << 20) * 4

    def busy():
        while not stop.is_set():
            work(data)

    thread = threading.Thread(target=busy)
    thread.start()
    try:
        return measure()
    finally:
        stop.set()
        thread.join()


def with_process(measure, code: str = BUSY_PROCESS) -> float:
    process = subprocess.Popen([sys.executable, "-c", code])
    try:
        time.sleep(0.3)
        return measure()
    finally:
        process.kill()
        process.wait()


def main() -> None:
    built = build(pbmsim.loads(cloth_text(100)))
    settings = replace(RunSettings.from_scene(built, backend="numpy"), duration=0.2, diagnostics=True)
    measure = lambda: run_seconds(built, settings)  # noqa: E731
    alone = measure()
    rows = [
        ("a busy second process (CRC32 in a loop)", with_process(measure)),
        ("a second process compressing LZ4 without pause", with_process(measure, LZ4_PROCESS)),
        ("a thread compressing LZ4 without pause", with_thread(lz4.frame.compress, measure)),
        ("a thread compressing zstd without pause", with_thread(zstandard.compress, measure)),
    ]
    print("### A 100×100 cloth run (numpy, 400 steps, diagnostics on) beside other work\n")
    print(f"| beside | run [s] | slower by |\n|---|---|---|\n| nothing | {alone:.3f} | |")
    for label, seconds in rows:
        print(f"| {label} | {seconds:.3f} | {(seconds / alone - 1) * 100:+.0f} % |")


if __name__ == "__main__":
    main()
