# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: dragged_rope
description: >
  The notes' mouse spring: a rope of 10 masses lying on the ground plane (no gravity)
  has its first particle dragged along an L-shaped path from 0.2 s to 3 s, and follows.
dim: 2
duration: 4.0
solver: {method: rk4, dt: 0.002}
output: {interval: 0.05}
defaults:
  mass: 0.05
  spring: {ks: 100, kd: 0.1}
generators:
  - type: chain
    name: rope
    n: 10
    start: [0, 0]
    end: [1.8, 0]
forces:
  - {type: drag, k: 0.05}
events:
  - kind: drag
    from: 0.2
    until: 3.0
    particle: rope[0]
    ks: 40
    kd: 1
    path:
      - {t: 0.2, x: [0, 0]}
      - {t: 1.5, x: [-1.5, 0]}
      - {t: 3.0, x: [-1.5, 1.5]}
