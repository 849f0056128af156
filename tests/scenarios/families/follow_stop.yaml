family: follow_stop
description: Single-lane road; a follower behind the ego (test fixture).
tests: SUMO traffic reacts to the externally driven ego (the follower brakes when the ego stops).
duration: 12.0
network:
  plain:
    nodes: [{id: W, x: 0.0, y: 0.0}, {id: E, x: 500.0, y: 0.0}]
    edges: [{id: WE, from: W, to: E, lanes: 1, speed: 16.7}]
ego: {route: [WE], position: 80.0, lane: 0, speed: 10.0}
actors:
  - {id: follower, kind: vehicle, route: [WE], position: 50.0, lane: 0, speed: 10.0}
