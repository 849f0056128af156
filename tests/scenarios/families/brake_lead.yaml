family: brake_lead
description: Single-lane road; the car ahead of the ego brakes to a stop at 3 s (test fixture).
tests: The scene cache (an actor whose speed changes between 2 Hz samples, so interpolation differs from the log).
duration: 10.0
network:
  plain:
    nodes: [{id: W, x: 0.0, y: 0.0}, {id: E, x: 400.0, y: 0.0}]
    edges: [{id: WE, from: W, to: E, lanes: 1, speed: 13.9}]
ego: {route: [WE], position: 50.0, lane: 0, speed: 10.0}
actors:
  - id: lead
    kind: vehicle
    route: [WE]
    position: 90.0
    lane: 0
    speed: 10.0
    events:
      - when: {time: 3.0}
        do: {kind: brake, speed: 0.0, decel: 3.0}
