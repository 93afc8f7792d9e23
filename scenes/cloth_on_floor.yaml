# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: cloth_on_floor
description: >
  A 10 x 10 cloth, tilted a little, falls onto a floor with friction: every particle
  lands, bounces a little and comes to rest; none ever ends a step behind the floor.
dim: 3
duration: 1.5
solver: {method: symplectic_euler, dt: 0.001}
output: {interval: 0.05}
defaults: {mass: 0.01, spring: {ks: 50, kd: 0.05}}
generators:
  - type: grid
    name: cloth
    nx: 10
    ny: 10
    origin: [-0.5, 0.3, -0.5]
    along_i: [1, 0, 0]
    along_j: [0, 0.2, 1]
    shear: true
forces:
  - {type: gravity}
walls:
  - {name: floor, point: [0, 0, 0], normal: [0, 1, 0], restitution: 0.2, friction: 0.4}
