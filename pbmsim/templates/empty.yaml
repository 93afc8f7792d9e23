# A starter scene made by `pbmsim new`: one particle and nothing acting on it yet.
# Check it with `pbmsim validate FILE`, run it with `pbmsim run FILE`; every field, default and
# unit is in docs/scene-format.md. Units are SI: m, s, kg, N.
version: 1
name: empty
description: >
  Say here what the scene shows.
dim: 2                              # 2 or 3 dimensions; every vector below has dim entries
duration: 1.0                       # [s] simulated time
solver: {method: rk4, dt: 0.001}    # or symplectic_euler, verlet, implicit_euler, rk45 (rtol/atol) ...
output: {interval: 0.01}            # a frame every 0.01 s [s]; add `viz: true` for Foxglove channels
particles:
  - {name: p, x: [0, 0], v: [1, 0], mass: 1}   # x [m], v [m/s], mass [kg]
# forces:
#   - {type: gravity}               # 9.81 m/s² along −y unless g is given
#   - {type: drag, k: 0.1}          # f = −k v [N·s/m]
#   - {type: spring, a: p, b: q, ks: 100, kd: 0.5}   # between two particles [N/m], [N·s/m]
# walls:
#   - {name: floor, point: [0, -1], normal: [0, 1], restitution: 0.5}
# events:
#   - {kind: nail, at: 0.5, particle: p}
