family: priority_cross
description: A priority junction; the ego drives straight on the major road while a minor-road car arrives (test fixture).
tests: Minor-road traffic yields to the ego at a priority junction.
duration: 12.0
network:
  plain:
    nodes:
      - {id: W, x: -150.0, y: 0.0}
      - {id: C, x: 0.0, y: 0.0, type: priority}
      - {id: E, x: 150.0, y: 0.0}
      - {id: S, x: 0.0, y: -150.0}
      - {id: N, x: 0.0, y: 150.0}
    edges:
      - {id: WC, from: W, to: C, lanes: 1, speed: 13.9, priority: 10}
      - {id: CE, from: C, to: E, lanes: 1, speed: 13.9, priority: 10}
      - {id: SC, from: S, to: C, lanes: 1, speed: 13.9, priority: 1}
      - {id: CN, from: C, to: N, lanes: 1, speed: 13.9, priority: 1}
ego: {route: [WC, CE], position: 60.0, lane: 0, speed: 10.0}
actors:
  - {id: minor, kind: vehicle, route: [SC, CN], position: 75.0, lane: 0, speed: 10.0}
