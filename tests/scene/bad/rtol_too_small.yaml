version: 1
name: bad
dim: 2
duration: 1.0
solver: {method: rk45, rtol: 1.0e-16}
particles:
  - {name: bob, x: [0, 0]}
