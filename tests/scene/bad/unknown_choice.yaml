version: 1
name: bad
duration: 1.0
solver: {method: rk5, dt: 0.01}
particles:
  - {name: a, x: [0, 0, 0]}
