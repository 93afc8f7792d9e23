# A starter scene made by `pbmsim new`: a chain of masses and springs hung between two nails.
# Check it with `pbmsim validate FILE`, run it with `pbmsim run FILE`; every field, default and
# unit is in docs/scene-format.md. Units are SI: m, s, kg, N.
version: 1
name: chain
description: >
  A chain of 10 masses nailed at both ends sags under gravity; damping in the springs
  lets it settle.
dim: 2
duration: 3.0                                # [s]
solver: {method: symplectic_euler, dt: 0.0005}   # stiff springs want a small dt (run warns if not)
output: {interval: 0.05}                     # [s]
defaults:
  mass: 0.1                                  # [kg] of every particle that gives none
  spring: {ks: 400, kd: 0.5}                 # [N/m], [N·s/m] of every spring that gives none
generators:
  # Particles rope[0] … rope[9] evenly from start to end, each joined to the next by a spring.
  - type: chain
    name: rope
    n: 10
    start: [-1, 0]
    end: [1, 0]
    pin: ['rope[0]', 'rope[-1]']             # nailed: they never move
forces:
  - {type: gravity}
  - {type: drag, k: 0.01}                    # a little air drag [N·s/m]
