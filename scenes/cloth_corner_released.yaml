# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: cloth_corner_released
description: >
  A 10 x 10 cloth hangs from its two top corners; at t = 1 s one corner is released
  and the cloth swings down from the other.
dim: 3
duration: 2.5
solver: {method: symplectic_euler, dt: 0.001}
output: {interval: 0.05}
defaults:
  mass: 0.01
  spring: {ks: 60, kd: 0.02}
generators:
  - type: grid
    name: cloth
    nx: 10
    ny: 10
    origin: [0, 1, 0]
    along_i: [1, 0, 0]
    along_j: [0, 0, 1]
    shear: {ks: 20}
    bend: {ks: 5}
    pin:
      - cloth[0,0]
      - cloth[-1,0]
forces:
  - {type: gravity}
  - {type: drag, k: 0.002}
events:
  - {kind: release, at: 1.0, particle: "cloth[-1,0]"}
