version: 1
name: bad
duration: 1.0
particles:
  - {name: a, x: [0, 0, 0]}
