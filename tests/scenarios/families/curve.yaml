family: curve
description: A curved single-lane road (test fixture).
tests: Frames at the SUMO boundary (rear axle to front bumper, radians to SUMO degrees).
duration: 12.0
network:
  plain:
    nodes: [{id: A, x: 0.0, y: 0.0}, {id: B, x: 200.0, y: 100.0}]
    edges:
      - id: AB
        from: A
        to: B
        lanes: 1
        speed: 13.9
        shape: [[0.0, 0.0], [50.0, 0.0], [90.0, 8.0], [125.0, 25.0], [155.0, 50.0], [180.0, 75.0], [200.0, 100.0]]
ego: {route: [AB], position: 20.0, lane: 0, speed: 8.0}
