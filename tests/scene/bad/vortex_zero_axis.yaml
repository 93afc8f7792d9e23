version: 1
name: bad
duration: 1.0
solver: {method: rk4, dt: 0.01}
particles:
  - {name: bob, x: [1, 0, 0]}
forces:
  - {type: field, kind: vortex, center: [0, 0, 0], axis: [0, 0, 0], strength: 1}
