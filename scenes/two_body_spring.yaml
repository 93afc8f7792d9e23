# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: two_body_spring
description: >
  Two free bodies on one spring (HARD_CASES S3): the separation oscillates as
  1 + 0.5 cos(omega t) with omega = sqrt(ks/mu), while the centre of mass drifts uniformly.
dim: 2
duration: 3.0
solver: {method: rk4, dt: 0.005}
output: {interval: 0.02}
particles:
  - {name: light, x: [0, 0], v: [0.2, 0.1], mass: 1}
  - {name: heavy, x: [1.5, 0], v: [0.2, 0.1], mass: 3}
forces:
  - {type: spring, a: light, b: heavy, ks: 30, kd: 0, rest: 1.0}
