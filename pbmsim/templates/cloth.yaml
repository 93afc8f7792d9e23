# A starter scene made by `pbmsim new`: a square cloth pinned at two corners, in 3-D.
# Check it with `pbmsim validate FILE`, run it with `pbmsim run FILE`; every field, default and
# unit is in docs/scene-format.md. Units are SI: m, s, kg, N.
version: 1
name: cloth
description: >
  A 12 x 12 cloth pinned at its two top corners falls and swings under gravity.
dim: 3
duration: 2.0                                    # [s]
solver: {method: symplectic_euler, dt: 0.001}    # implicit_euler takes stiffer cloths with larger dt
output: {interval: 0.02}                         # [s]
defaults:
  mass: 0.01                                     # [kg] per particle
  spring: {ks: 60, kd: 0.02}                     # [N/m], [N·s/m]
generators:
  # Particles cloth[i,j], 12 x 12 over 1.1 m x 1.1 m (along_i, along_j), with structural
  # (neighbours), shear (diagonals) and bend (next but one) springs.
  - type: grid
    name: cloth
    nx: 12
    ny: 12
    origin: [0, 1, 0]
    along_i: [1.1, 0, 0]
    along_j: [0, 0, 1.1]
    structural: true
    shear: {ks: 20}
    bend: {ks: 5}
    pin: ['cloth[0,0]', 'cloth[-1,0]']
forces:
  - {type: gravity}
  - {type: drag, k: 0.002}
