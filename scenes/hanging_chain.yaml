# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: hanging_chain
description: >
  A chain of 12 masses hung between two nails, released straight and left to sag
  under gravity; light damping lets it settle towards the catenary-like rest shape.
dim: 2
duration: 3.0
solver: {method: symplectic_euler, dt: 0.0005}
output: {interval: 0.05}
defaults:
  mass: 0.1
  spring: {ks: 400, kd: 0.5}
generators:
  - type: chain
    name: rope
    n: 12
    start: [-1, 0]
    end: [1, 0]
    pin:
      - rope[0]
      - rope[-1]
forces:
  - {type: gravity}
