"""The seed's design as Python objects: a Particle struct per particle, one force object per
spring with its own apply method, and a solver loop over lists (the course notes' C structs,
transcribed). The baseline the vectorized paths are measured against (benchmarks/performance.py).
"""

from __future__ import annotations

import math


class Particle:
    __slots__ = ("x", "v", "f", "m", "fixed")

    def __init__(self, x, v, m, fixed):
        self.x, self.v, self.f, self.m, self.fixed = list(x), list(v), [0.0, 0.0, 0.0], m, fixed


class Gravity:
    def __init__(self, particles, g):
        self.particles, self.g = particles, g

    def apply(self):
        for p in self.particles:
            p.f[0] += p.m * self.g[0]
            p.f[1] += p.m * self.g[1]
            p.f[2] += p.m * self.g[2]


class Spring:
    __slots__ = ("a", "b", "ks", "kd", "r")

    def __init__(self, a, b, ks, kd, r):
        self.a, self.b, self.ks, self.kd, self.r = a, b, ks, kd, r

    def apply(self):
        a, b = self.a, self.b
        dx = [a.x[k] - b.x[k] for k in range(3)]
        dv = [a.v[k] - b.v[k] for k in range(3)]
        length = math.sqrt(dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2])
        if length <= 1e-12:
            return
        mag = (self.ks * (length - self.r) + self.kd * (dv[0] * dx[0] + dv[1] * dx[1] + dv[2] * dx[2]) / length) / length
        for k in range(3):
            a.f[k] -= mag * dx[k]
            b.f[k] += mag * dx[k]


class NaiveSystem:
    """Built from a pbmsim system's arrays (same particles, springs, gravity)."""

    def __init__(self, x, v, mass, fixed, weight, a, b, ks, kd, rest):
        self.particles = [Particle(x[i], v[i], float(mass[i]), bool(fixed[i])) for i in range(len(x))]
        g = (weight[0] / mass[0]).tolist() if len(weight) else [0.0, 0.0, 0.0]
        self.forces = [Gravity(self.particles, g)] + [
            Spring(self.particles[i], self.particles[j], k, c, r) for i, j, k, c, r in zip(a, b, ks, kd, rest)
        ]

    def step(self, h):
        """Clear forces, every force object adds in, then symplectic Euler per particle."""
        for p in self.particles:
            p.f[0] = p.f[1] = p.f[2] = 0.0
        for force in self.forces:
            force.apply()
        for p in self.particles:
            if p.fixed:
                continue
            for k in range(3):
                p.v[k] += h * p.f[k] / p.m
                p.x[k] += h * p.v[k]
