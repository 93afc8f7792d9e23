"""What the log tests share: frames with awkward values, and a log of them written the usual way."""

import math
import struct
from pathlib import Path

import numpy as np

from pbmsim.log import LogWriter

REPO = Path(__file__).resolve().parents[2]
INTEROP = Path(__file__).resolve().parent / "interop"
RUN = {"pbmsim": "0.1.0", "command": "pbmsim run scene.yaml", "dt": "0.001"}
RUN_END = {"status": "ok", "steps": "40", "wall_seconds": "1.5", "reason": ""}
SCENE = b"# a scene\nparticles:\n  - {x: [0, 0], v: [1, 0]}\n"
NAN_PAYLOAD = np.frombuffer(struct.pack("<Q", 0x7FF8_0000_0BAD_F00D), dtype="<f8")[0]


def bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


def frame(i: int, n: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (n, 2) of frame i, with awkward values sprinkled in."""
    x = np.arange(2 * n, dtype=np.float64).reshape(n, 2) * (i + 1) / 7
    v = -x / 3
    x[0] = [NAN_PAYLOAD, -0.0]
    v[0] = [np.inf, -np.inf]
    return x, v


def write_log(path: Path, frames: int = 40, *, n: int = 16, **kwargs) -> Path:
    """Write a typical log: one state (of ``n`` particles) and one diagnostics message per frame,
    a few events."""
    kwargs.setdefault("flush_seconds", math.inf)  # chunk boundaries by size only: deterministic
    w = LogWriter(path, **kwargs)
    w.start(run=RUN, scene_name="scene.yaml", scene_bytes=SCENE)
    for i in range(frames):
        t = i * 0.01
        w.write_state(t, 10 * i, i // 20, *frame(i, n))
        w.write_diagnostics(t, {"kinetic_energy": 0.5 * i, "residual": math.nan if i == 3 else 1e-12})
        if i % 10 == 0:
            w.write_event(t, {"kind": "collision", "a": i, "b": i + 1})
    return w.finish(RUN_END)


def assert_frames_are_prefix(log, count: int | None = None, n: int = 16) -> None:
    if count is not None:
        assert len(log.frames) == count
    for i, f in enumerate(log.frames):
        x, v = frame(i, n)
        assert (f.t, f.step, f.layout) == (i * 0.01, 10 * i, i // 20)
        assert bits(f.x) == bits(x) and bits(f.v) == bits(v)
