# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: sinusoidal_wind
description: >
  A particle with drag pushed by a wind F0 sin(Omega t) (HARD_CASES S14): it oscillates
  about a mean position that tends to F0/(k Omega) with no drift.
dim: 2
duration: 10.0
solver: {method: rk4, dt: 0.01}
output: {interval: 0.05}
particles:
  - {name: leaf, x: [0, 0], mass: 1}
forces:
  - {type: field, kind: wind, amplitude: [2, 0], omega: 3.0}
  - {type: drag, k: 0.5}
