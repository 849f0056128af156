family: straddle
description: Two lanes; a car in the left lane behind the ego (test fixture).
tests: Traffic in a second lane reacts to an ego straddling both lanes (the shadow vehicle).
duration: 12.0
network:
  plain:
    nodes: [{id: W, x: 0.0, y: 0.0}, {id: E, x: 600.0, y: 0.0}]
    edges: [{id: WE, from: W, to: E, lanes: 2, speed: 16.7}]
ego: {route: [WE], position: 100.0, lane: 0, speed: 8.0}
actors:
  - {id: left_follower, kind: vehicle, route: [WE], position: 50.0, lane: 1, speed: 12.0}
