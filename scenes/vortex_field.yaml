# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: vortex_field
description: >
  Four particles swirl in a softened free vortex around the origin while drag
  takes energy out; they settle into orbits where drag balances the swirl.
dim: 2
duration: 5.0
solver: {method: rk4, dt: 0.005}
output: {interval: 0.05}
particles:
  - {name: p1, x: [1, 0]}
  - {name: p2, x: [0, 1.5]}
  - {name: p3, x: [-2, 0]}
  - {name: p4, x: [0, -0.5], v: [0.5, 0]}
forces:
  - {type: field, kind: vortex, center: [0, 0], strength: 2.0, falloff: 2, core: 0.1}
  - {type: field, kind: radial, center: [0, 0], strength: -1.0, falloff: -1, mass_scaled: true}
  - {type: drag, k: 0.3}
