version: 1
name: bad
dim: 2
duration: 1.0
solver: {method: rk4, dt: 0.01}
particles:
  - {name: a, x: [0, 0], mas: 2}
