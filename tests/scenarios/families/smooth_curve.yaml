family: smooth_curve
description: A single-lane road with a smooth 90-degree left bend of radius 200 m, drawn every 3.75 degrees (test fixture).
tests: PDM-Closed follows a curved centreline (0.7 m/s^2 lateral at the 12 m/s limit).
duration: 14.0
network:
  plain:
    nodes: [{id: A, x: 0.0, y: 0.0}, {id: B, x: 240.0, y: 260.0}]
    edges:
      - id: AB
        from: A
        to: B
        lanes: 1
        speed: 12.0
        shape: [[0.00, 0.00], [40.00, 0.00], [53.08, 0.43], [66.11, 1.71], [79.02, 3.84], [91.76, 6.81], [104.29, 10.61],
                [116.54, 15.22], [128.46, 20.63], [140.00, 26.79], [151.11, 33.71], [161.75, 41.33], [171.87, 49.63],
                [181.42, 58.58], [190.37, 68.13], [198.67, 78.25], [206.29, 88.89], [213.21, 100.00], [219.37, 111.54],
                [224.78, 123.46], [229.39, 135.71], [233.19, 148.24], [236.16, 160.98], [238.29, 173.89], [239.57, 186.92],
                [240.00, 200.00], [240.00, 260.00]]
ego: {route: [AB], position: 20.0, lane: 0, speed: 10.0}
