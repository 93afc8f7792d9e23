"""The scenes the fuzz tests mutate: every example scene and small scenes that together use
every part of the format (walls, every kind of event, generators, expression fields, adaptive and
implicit solvers), as text and as data."""

from __future__ import annotations

from pathlib import Path

from pbmsim.scene.yaml_data import load_text

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = {p.stem: p.read_text(encoding="utf-8") for p in sorted((ROOT / "scenes").glob("*.yaml"))}

# Small scenes that together use every part of the format.
EXTRA = {
    "walls_and_events": """\
version: 1
name: walls_and_events
dim: 2
duration: 1.0
solver: {method: rk4, dt: 0.01}
output: {interval: 0.1, diagnostics: true}
defaults: {mass: 0.5, spring: {ks: 50, kd: 0.1}}
particles:
  - {name: nail, x: [0, 2], fixed: true}
  - {name: bob, x: [1, 2], v: [0, 0], mass: 1}
  - {name: ball, x: [2, 1]}
generators:
  - {type: chain, name: rope, n: 4, start: [-1, 1], end: [-2, 1], pin: ['rope[0]'], rest: 0.3}
forces:
  - {type: gravity, name: g, g: [0, -9.81]}
  - {type: drag, name: air, k: 0.1, applies_to: [bob, ball]}
  - {type: spring, name: tie, a: nail, b: bob, ks: 100, kd: 1, rest: 1.0}
  - {type: field, kind: wind, name: wind, amplitude: [1, 0], omega: 2.0, phase: 0.5}
walls:
  - {name: floor, point: [0, 0], normal: [0, 1], restitution: 0.5, friction: 0.3}
  - {name: side, point: [5, 0], normal: [-1, 0], applies_to: '*', epsilon: 1.0e-6, rest_speed: 0.01}
events:
  - {kind: create, at: 0.1, particle: {name: drop, x: [0.5, 1.5], v: [0, -1], mass: 0.2}}
  - kind: create
    at: 0.2
    generator: {type: chain, name: net, n: 3, start: [3, 1], end: [4, 1], pin: ['net[-1]']}
  - {kind: attach, at: 0.2, spring: hang, a: drop, b: 'net[0]', ks: 20, kd: 0.05, rest: 0.3}
  - {kind: detach, at: 0.5, spring: tie}
  - {kind: nail, at: 0.3, particle: ball, point: [2, 1.5]}
  - {kind: release, at: 0.6, particle: [ball], v: [1, 0]}
  - kind: drag
    from: 0.1
    until: 0.8
    particle: 'rope[-1]'
    ks: 40
    kd: 1
    path:
      - {t: 0.1, x: [-2, 1]}
      - {t: 0.8, x: [-2, 2]}
  - {kind: set, at: 0.4, target: g, values: {g: [0, -5]}}
  - {kind: set, at: 0.4, target: floor, values: {restitution: 0.2, friction: 0.1}}
  - {kind: disable, at: 0.3, force: wind}
  - {kind: enable, at: 0.7, force: wind}
check: {atol: 1.0e-9, rtol: 0}
""",
    "cloth_fields_3d": """\
version: 1
name: cloth_fields_3d
description: every built-in field on a small cloth, with an adaptive solver
dim: 3
duration: 0.5
solver: {method: rk45, rtol: 1.0e-5, atol: 1.0e-8, max_step: 0.01}
output: {interval: 0.05}
generators:
  - type: grid
    name: cloth
    nx: 3
    ny: 4
    origin: [0, 1, 0]
    along_i: [1, 0, 0]
    along_j: [0, 0, 1]
    mass: 0.01
    structural: {ks: 60, kd: 0.02}
    shear: true
    bend: {ks: 5}
    pin: ['cloth[0,*]', 'cloth[-1,0]']
forces:
  - {type: field, kind: vortex, name: swirl, center: [0, 0, 0], axis: [0, 1, 0], strength: 0.5, falloff: 2, core: 0.1}
  - {type: field, kind: radial, center: [0.5, 2, 0.5], strength: -0.1, falloff: 2, core: 0.05, mass_scaled: true}
  - {type: field, kind: uniform, force: [0, -0.05, 0], applies_to: 'cloth[1:3,*]'}
walls:
  - {name: floor, point: [0, 0, 0], normal: [0, 1, 0], restitution: 0.1, friction: 0.5, static_friction: 0.6}
events:
  - {kind: set, at: 0.2, target: swirl, values: {strength: 1.0, axis: [0, 0, 1]}}
""",
    "expressions": """\
version: 1
name: expressions
dim: 2
duration: 0.5
solver: {method: verlet, dt: 0.005}
output: {interval: 0.05, diagnostics: false}
particles:
  - {name: p, x: [1, 0], v: [0, 1]}
  - {name: q, x: [0, 1], mass: 2}
forces:
  - type: field
    kind: expression
    name: trap
    params: {k: 4.0, c: 0.5, n: 2}
    fx: "-k*x - c*vx + where(t > 0.2, 0.1, 0)"
    fy: "-k*y*abs(y)**n + clip(sin(t), -0.5, 0.5) if y < 1 else -m*9.81"
    applies_to: [p, q]
events:
  - {kind: set, at: 0.25, target: trap, values: {params: {k: 1.0, c: 0.1, n: 1}}}
  - {kind: set, at: 0.3, target: trap, values: {fx: "-x"}}
""",
    "implicit_chain": """\
version: 1
name: implicit_chain
dim: 3
duration: 0.2
solver: {method: implicit_euler, dt: 0.01}
particles:
  - {name: anchor, x: [0, 0, 0], fixed: true}
generators:
  - {type: chain, name: rope, n: 5, start: [0.1, 0, 0], end: [1, 0, 0], mass: 0.1, ks: 1000, kd: 1}
forces:
  - {type: gravity}
  - {type: spring, a: anchor, b: 'rope[0]', rest: 0, ks: 500}
""",
}
BASES = {**EXAMPLES, **EXTRA}
BASE_DATA = {name: load_text(text, name).data for name, text in BASES.items()}


def scene_names(data) -> list[str]:
    """Names and selectors that appear in a scene (values to swap in)."""
    out: set[str] = set()

    def visit(node):
        if isinstance(node, dict):
            for key, value in node.items():
                if key in ("name", "a", "b", "particle", "target", "force", "spring") and isinstance(value, str):
                    out.add(value)
                visit(value)
        elif isinstance(node, list):
            for item in node:
                visit(item)

    visit(data)
    return sorted(out)


NAMES = sorted({n for data in BASE_DATA.values() for n in scene_names(data)})
