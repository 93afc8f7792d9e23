# A starter scene made by `pbmsim new`: a ball thrown onto a floor, bouncing until it rests.
# Check it with `pbmsim validate FILE`, run it with `pbmsim run FILE`; every field, default and
# unit is in docs/scene-format.md. Units are SI: m, s, kg, N.
version: 1
name: bouncing
description: >
  A ball thrown sideways from 1 m bounces on a floor with restitution 0.7 and a little
  friction, and comes to rest on it.
dim: 2
duration: 4.0                       # [s]
solver: {method: verlet, dt: 0.001} # [s]; collisions are found at their exact time inside a step
output: {interval: 0.02}            # [s]
particles:
  - {name: ball, x: [0, 1], v: [1, 0], mass: 0.5}    # [m], [m/s], [kg]
forces:
  - {type: gravity}                 # 9.81 m/s² along −y
walls:
  # A plane through `point` whose `normal` points to the free side. Bounces keep
  # `restitution` of the normal speed; `friction` is the Coulomb coefficient.
  - {name: floor, point: [0, 0], normal: [0, 1], restitution: 0.7, friction: 0.2}
