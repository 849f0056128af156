family: parked_ahead
description: A car parked on the ego's only lane (test fixture).
tests: Collisions with the externally driven ego are real, in SUMO and in NC.
duration: 8.0
network:
  plain:
    nodes: [{id: W, x: 0.0, y: 0.0}, {id: E, x: 400.0, y: 0.0}]
    edges: [{id: WE, from: W, to: E, lanes: 1, speed: 16.7}]
ego: {route: [WE], position: 50.0, lane: 0, speed: 10.0}
actors:
  - {id: parked, kind: parked, route: [WE], position: 100.0, lane: 0}
