"""The cloth benchmark on warp-lang's CPU backend (pip install "pbmsim[bench]"): the same law,
gravity, nails and symplectic Euler, written as warp kernels with atomic scatter — the idiomatic
warp formulation. Used by benchmarks/performance.py when warp is installed."""

from __future__ import annotations

import numpy as np
import warp as wp

wp.config.quiet = True


@wp.kernel
def _springs(x: wp.array(dtype=wp.vec3d), v: wp.array(dtype=wp.vec3d), a: wp.array(dtype=wp.int32),
             b: wp.array(dtype=wp.int32), ks: wp.array(dtype=wp.float64), kd: wp.array(dtype=wp.float64),
             rest: wp.array(dtype=wp.float64), f: wp.array(dtype=wp.vec3d)):
    s = wp.tid()
    i = a[s]
    j = b[s]
    dx = x[i] - x[j]
    dv = v[i] - v[j]
    length = wp.length(dx)
    if length > wp.float64(1e-12):
        inv = wp.float64(1.0) / length
        mag = (ks[s] * (length - rest[s]) + kd[s] * wp.dot(dv, dx) * inv) * inv
        force = dx * mag
        wp.atomic_sub(f, i, force)
        wp.atomic_add(f, j, force)


@wp.kernel
def _integrate(x: wp.array(dtype=wp.vec3d), v: wp.array(dtype=wp.vec3d), f: wp.array(dtype=wp.vec3d),
               weight: wp.array(dtype=wp.vec3d), inv_mass: wp.array(dtype=wp.float64), h: wp.float64):
    p = wp.tid()
    v[p] = v[p] + f[p] * (h * inv_mass[p])
    x[p] = x[p] + v[p] * h
    f[p] = weight[p]  # the next step's accumulator starts at gravity


class WarpCloth:
    def __init__(self, x, v, inv_mass, weight, a, b, ks, kd, rest):
        wp.init()
        dev = "cpu"
        vec = lambda arr: wp.array(np.ascontiguousarray(arr, np.float64), dtype=wp.vec3d, device=dev)  # noqa: E731
        self.x, self.v, self.weight = vec(x), vec(v), vec(weight)
        self.f = vec(weight)
        self.inv_mass = wp.array(np.asarray(inv_mass, np.float64), dtype=wp.float64, device=dev)
        self.a = wp.array(np.asarray(a, np.int32), dtype=wp.int32, device=dev)
        self.b = wp.array(np.asarray(b, np.int32), dtype=wp.int32, device=dev)
        self.ks, self.kd, self.rest = (wp.array(np.asarray(q, np.float64), dtype=wp.float64, device=dev)
                                       for q in (ks, kd, rest))
        self.n, self.m = len(x), len(a)

    def steps(self, h: float, count: int) -> None:
        for _ in range(count):
            wp.launch(_springs, dim=self.m, inputs=[self.x, self.v, self.a, self.b, self.ks, self.kd, self.rest, self.f],
                      device="cpu")
            wp.launch(_integrate, dim=self.n, inputs=[self.x, self.v, self.f, self.weight, self.inv_mass, wp.float64(h)],
                      device="cpu")
        wp.synchronize()

    def positions(self) -> np.ndarray:
        return self.x.numpy()
