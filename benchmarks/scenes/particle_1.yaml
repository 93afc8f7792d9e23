# yaml-language-server: $schema=../../schemas/scene.schema.json
# The performance benchmark's smallest scene: one particle thrown through air, 10,000 verlet
# steps, so that what a frame costs (diagnostics, the log's messages) is what is measured.
version: 1
name: particle_1
description: One particle under gravity and drag for the per-frame cost benchmark.
dim: 3
duration: 1.0
solver: {method: verlet, dt: 0.0001}
output: {interval: 0.1}
particles:
  - {name: ball, x: [0, 1, 0], v: [3, 4, 0], mass: 0.2}
forces:
  - {type: gravity}
  - {type: drag, k: 0.05}
