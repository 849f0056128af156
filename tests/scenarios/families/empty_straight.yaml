family: empty_straight
description: A straight single-lane road with no other road users (test fixture).
tests: PDM-Closed's proposals (lateral offsets, speed profiles) on an empty straight road.
duration: 6.0
network:
  plain:
    nodes: [{id: W, x: 0.0, y: 0.0}, {id: E, x: 400.0, y: 0.0}]
    edges: [{id: WE, from: W, to: E, lanes: 1, speed: 15.0}]
ego: {route: [WE], position: 50.0, lane: 0, speed: 10.0}
