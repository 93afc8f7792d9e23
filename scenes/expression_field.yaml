# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: expression_field
description: >
  A charged particle in a magnetic-like field written as expressions: the force
  q (v x B) with B along z turns the particle in a circle of radius m v / (q B),
  and a weak anharmonic trap pulls it back along z.
dim: 3
duration: 4.0
solver: {method: rk4, dt: 0.002}
output: {interval: 0.05}
particles:
  - {name: ion, x: [0, 0, 0.5], v: [1, 0, 0], mass: 1}
forces:
  - type: field
    kind: expression
    params: {qB: 2.0, k: 4.0, c: 1.0}
    fx: "qB * vy"
    fy: "-qB * vx"
    fz: "-k * z - c * z**3"
