"""pbmsim bench --backend: every point of a sweep runs on the backend given."""

from __future__ import annotations

from pbmsim.tools.bench import problems as P
from pbmsim.tools.bench.sweep import sweep_one


def test_the_backend_given_is_the_one_every_point_runs_on(monkeypatch):
    import pbmsim

    seen = []
    real = pbmsim.simulate

    def recording(*args, **kwargs):
        seen.append(kwargs.get("backend"))
        return real(*args, **kwargs)

    monkeypatch.setattr(pbmsim, "simulate", recording)
    rows = sweep_one(P.PROBLEMS["damped_oscillator"], "rk4", quick=True, backend="numpy")
    assert rows and seen and set(seen) == {"numpy"}
