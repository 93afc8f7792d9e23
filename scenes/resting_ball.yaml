# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: resting_ball
description: >
  A 2 kg ball at rest on a floor (HARD_CASES S5): the wall cancels the normal force, so
  the ball stays exactly where it is and the contact force is exactly m g = 19.62 N.
dim: 3
duration: 10.0
solver: {method: rk4, dt: 0.01}
output: {interval: 0.5}
particles:
  - {name: ball, x: [0.3, 0, 0], mass: 2}
forces:
  - {type: gravity}
walls:
  - {name: floor, point: [0, 0, 0], normal: [0, 1, 0], restitution: 0.5}
