family: stopped_lead
description: A car parked on the ego's only lane 80 m ahead, with time to stop behind it (test fixture).
tests: PDM-Closed brakes to a stop behind a stopped lead without collision.
duration: 14.0
network:
  plain:
    nodes: [{id: W, x: 0.0, y: 0.0}, {id: E, x: 400.0, y: 0.0}]
    edges: [{id: WE, from: W, to: E, lanes: 1, speed: 13.9}]
ego: {route: [WE], position: 50.0, lane: 0, speed: 10.0}
actors:
  - {id: parked, kind: parked, route: [WE], position: 130.0, lane: 0}
