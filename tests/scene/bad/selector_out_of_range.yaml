version: 1
name: bad
dim: 2
duration: 1.0
solver: {method: rk4, dt: 0.01}
generators:
  - {type: chain, name: rope, n: 3, start: [0, 0], end: [2, 0]}
forces:
  - {type: drag, k: 1, applies_to: "rope[5]"}
