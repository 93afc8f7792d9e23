version: 1
name: bad
dim: 2
duration: 1.0
solver: {method: rk4, dt: 0.01}
particles:
  - {name: bob, x: [0, 0]}
  - {name: ann, x: [1, 0, 2]}
forces:
  - {type: gravity, g: [0, -9.81, 0]}
  - {type: spring, a: bob, b: anne}
