version: 1
name: bad
dim: 2
duration: 1.0
solver: {method: rk4, dt: 0.01}
particles:
  - {name: bob, x: [0, 0]}
forces:
  - {type: field, kind: expression, fx: "-k*x.tofile(1)", params: {k: 2}}
