# yaml-language-server: $schema=../../schemas/scene.schema.json
# The performance benchmark's cloth (issue 7): a 316×316 grid with structural and shear
# springs, damped, hanging from two corners under gravity; symplectic Euler.
# Run it with: pbmsim run benchmarks/scenes/cloth_316.yaml --backend numpy|compiled
version: 1
name: cloth_316
description: 316x316 damped cloth (structural + shear springs) for the performance benchmark.
dim: 3
duration: 0.1
solver: {method: symplectic_euler, dt: 0.0005}
output: {interval: 0.01}
defaults: {mass: 0.01, spring: {ks: 200, kd: 0.02}}
generators:
  - type: grid
    name: cloth
    nx: 316
    ny: 316
    origin: [0, 0, 0]
    along_i: [1, 0, 0]
    along_j: [0, 0, 1]
    structural: true
    shear: true
    pin: ["cloth[0,0]", "cloth[-1,0]"]
forces:
  - {type: gravity}
