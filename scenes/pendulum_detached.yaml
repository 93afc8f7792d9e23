# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: pendulum_detached
description: >
  A bob swings on a stiff spring from a nail; at t = 0.8 s, just past the bottom of
  its swing, the spring is detached and the bob flies off on a parabola.
dim: 2
duration: 1.6
solver: {method: verlet, dt: 0.0005}
output: {interval: 0.02}
particles:
  - {name: nail, x: [0, 0], fixed: true}
  - {name: bob, x: [1, 0], mass: 1}
forces:
  - {type: gravity}
  - {type: spring, name: rod, a: nail, b: bob, ks: 5000, kd: 0.5, rest: 1.0}
events:
  - {kind: detach, at: 0.8, spring: rod}
