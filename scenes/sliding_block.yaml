# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: sliding_block
description: >
  A block launched down a 30 degree incline at 2 m/s with Coulomb friction mu = 0.7
  > tan 30 (HARD_CASES S6): it decelerates at g (mu cos - sin) = 1.042 m/s^2, stops after
  1.919 s and 1.919 m, and static friction then holds it exactly in place.
dim: 2
duration: 3.0
solver: {method: rk4, dt: 0.001}
output: {interval: 0.02}
particles:
  - {name: block, x: [0, 0], v: [1.7320508075688772, -1.0]}
forces:
  - {type: gravity}
walls:
  - name: slope
    point: [0, 0]
    normal: [0.5, 0.8660254037844386]
    restitution: 0
    friction: 0.7
