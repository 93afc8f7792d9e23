version: 1
name: bad
dim: 2
duration: 1.0
solver: {method: rk4, dt: 0.01}
particles:
  - {name: bob, x: [0, -1]}
walls:
  - {name: floor, point: [0, 0], normal: [0, 1]}
