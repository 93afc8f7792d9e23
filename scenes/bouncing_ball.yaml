# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: bouncing_ball
description: >
  A ball dropped from 1 m onto a floor with restitution 0.8 (HARD_CASES S4): impacts at
  t_n = t0 [1 + 2 kr (1 - kr^n)/(1 - kr)], apexes kr^(2n), and rest at t_inf = 4.0637 s,
  where the Zeno switch turns the last tiny bounces into resting contact.
dim: 2
duration: 5.0
solver: {method: verlet, dt: 0.001}
output: {interval: 0.02}
particles:
  - {name: ball, x: [0, 1]}
forces:
  - {type: gravity}
walls:
  - {name: floor, point: [0, 0], normal: [0, 1], restitution: 0.8}
