# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: particles_in_a_box
description: >
  Three particles thrown around inside a unit box of five walls (open at the top)
  under gravity, bouncing off the floor, the sides and the corners.
dim: 3
duration: 3.0
solver: {method: verlet, dt: 0.001}
output: {interval: 0.02}
particles:
  - {name: a, x: [0.5, 0.5, 0.5], v: [3, -7, 2]}
  - {name: b, x: [0.2, 0.8, 0.3], v: [-5, 1, -4]}
  - {name: c, x: [0.7, 0.2, 0.9], v: [1, 6, 5]}
forces:
  - {type: gravity}
walls:
  - {name: floor, point: [0, 0, 0], normal: [0, 1, 0], restitution: 0.9}
  - {name: west, point: [0, 0, 0], normal: [1, 0, 0], restitution: 0.9}
  - {name: east, point: [1, 0, 0], normal: [-1, 0, 0], restitution: 0.9}
  - {name: south, point: [0, 0, 0], normal: [0, 0, 1], restitution: 0.9}
  - {name: north, point: [0, 0, 1], normal: [0, 0, -1], restitution: 0.9}
