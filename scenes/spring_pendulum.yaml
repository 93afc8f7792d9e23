# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: spring_pendulum
description: >
  A bob on a stiff spring to a nail, released at 30 degrees: a pendulum whose period is
  close to the rigid one, 2 pi sqrt(L/g) (1 + theta0^2/16 + ...), slightly longer (HARD_CASES S12).
dim: 3
duration: 4.0
solver: {method: verlet, dt: 0.001}
output: {interval: 0.02}
particles:
  - {name: nail, x: [0, 0, 0], fixed: true}
  - {name: bob, x: [0.5, -0.8660254037844386, 0], mass: 1}
forces:
  - {type: gravity}
  - {type: spring, a: nail, b: bob, ks: 10000, kd: 0, rest: 1.0}
