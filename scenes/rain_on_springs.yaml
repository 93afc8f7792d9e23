# yaml-language-server: $schema=../schemas/scene.schema.json
version: 1
name: rain_on_springs
description: >
  Rain on a trampoline: a chain net is pinned at both ends, and every 0.3 s a drop is
  created above one of its nodes and hung from it by a soft spring, so the drops fall,
  bounce on their springs and pull the net down one after another.
dim: 2
duration: 2.5
solver: {method: rk4, dt: 0.001}
output: {interval: 0.05}
defaults:
  mass: 0.05
  spring: {ks: 300, kd: 0.3}
generators:
  - type: chain
    name: net
    n: 7
    start: [0, 0]
    end: [3, 0]
    pin:
      - net[0]
      - net[-1]
forces:
  - {type: gravity}
  - {type: drag, k: 0.01}
events:
  - {kind: create, at: 0.3, particle: {name: drop1, x: [1.0, 0.6], mass: 0.1}}
  - {kind: attach, at: 0.3, spring: hang1, a: drop1, b: "net[2]", ks: 20, kd: 0.05, rest: 0.3}
  - {kind: create, at: 0.6, particle: {name: drop2, x: [2.0, 0.6], mass: 0.1}}
  - {kind: attach, at: 0.6, spring: hang2, a: drop2, b: "net[4]", ks: 20, kd: 0.05, rest: 0.3}
  - {kind: create, at: 0.9, particle: {name: drop3, x: [1.5, 0.6], v: [0, -1], mass: 0.1}}
  - {kind: attach, at: 0.9, spring: hang3, a: drop3, b: "net[3]", ks: 20, kd: 0.05, rest: 0.3}
  - {kind: create, at: 1.2, particle: {name: drop4, x: [0.5, 0.6], mass: 0.1}}
  - {kind: attach, at: 1.2, spring: hang4, a: drop4, b: "net[1]", ks: 20, kd: 0.05, rest: 0.3}
  - {kind: create, at: 1.5, particle: {name: drop5, x: [2.5, 0.6], mass: 0.1}}
  - {kind: attach, at: 1.5, spring: hang5, a: drop5, b: "net[5]", ks: 20, kd: 0.05, rest: 0.3}
