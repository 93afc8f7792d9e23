# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: projectile_drag
description: >
  A ball thrown at 45 degrees through air with linear drag (HARD_CASES S1):
  x(t) = v_inf t + tau (v0 - v_inf)(1 - exp(-t/tau)), tau = m/k = 2 s.
dim: 2
duration: 2.0
solver: {method: rk4, dt: 0.01}
output: {interval: 0.05}
particles:
  - {name: ball, x: [0, 0], v: [10, 10], mass: 1}
forces:
  - {type: gravity}
  - {type: drag, k: 0.5}
