# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: kepler_orbit
description: >
  A planet on an eccentric orbit (e = 0.5) around a fixed sun under an inverse-square
  attraction (HARD_CASES S13); the period is 2 pi and the orbit closes on itself.
dim: 2
duration: 6.283185307179586
solver: {method: verlet, dt: 0.001}
output: {interval: 0.05}
particles:
  - {name: planet, x: [0.5, 0], v: [0, 1.7320508075688772], mass: 1}
forces:
  - {type: field, kind: radial, center: [0, 0], strength: -1.0, falloff: 2, mass_scaled: true}
