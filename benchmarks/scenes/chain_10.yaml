# yaml-language-server: $schema=../../schemas/scene.schema.json
# The performance benchmark's small scene (issue 7): a 10-particle damped chain nailed at one
# end, many steps between frames, so per-step overhead is what is measured.
version: 1
name: chain_10
description: 10-particle damped chain for the per-step overhead benchmark.
dim: 3
duration: 1.0
solver: {method: symplectic_euler, dt: 0.0001}
output: {interval: 0.1}
defaults: {mass: 0.1, spring: {ks: 100, kd: 0.1}}
generators:
  - type: chain
    name: rope
    n: 10
    start: [0, 0, 0]
    end: [1, 0, 0]
    pin: ["rope[0]"]
forces:
  - {type: gravity}
