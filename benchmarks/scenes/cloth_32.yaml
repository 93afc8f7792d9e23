# yaml-language-server: $schema=../../schemas/scene.schema.json
# The performance benchmark's cloth (issue 7): a 32×32 grid with structural and shear
# springs, damped, hanging from two corners under gravity; symplectic Euler.
# Run it with: pbmsim run benchmarks/scenes/cloth_32.yaml --backend numpy|compiled
version: 1
name: cloth_32
description: 32x32 damped cloth (structural + shear springs) for the performance benchmark.
dim: 3
duration: 0.1
solver: {method: symplectic_euler, dt: 0.0005}
output: {interval: 0.01}
defaults: {mass: 0.01, spring: {ks: 200, kd: 0.02}}
generators:
  - type: grid
    name: cloth
    nx: 32
    ny: 32
    origin: [0, 0, 0]
    along_i: [1, 0, 0]
    along_j: [0, 0, 1]
    structural: true
    shear: true
    pin: ["cloth[0,0]", "cloth[-1,0]"]
forces:
  - {type: gravity}
