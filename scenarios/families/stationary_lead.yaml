family: stationary_lead
description: Two-lane one-way road; a car stands still in the ego's lane ahead (broken down), the left lane is free.
tests: Detecting a stationary obstacle in the own lane early and either stopping behind it or changing lanes around it (Euro NCAP CCRs).
duration: 18.0
network:
  plain:
    nodes:
      - {id: W, x: 0.0, y: 0.0}
      - {id: E, x: 600.0, y: 0.0}
    edges:
      - {id: WE, from: W, to: E, lanes: 2, speed: $limit}
parameters:
  limit: {uniform: [13.0, 16.7]}       # [m/s]
  ego_speed: {uniform: [10.0, 14.0]}
  ego_start: {uniform: [40.0, 60.0]}   # [m] rear axle along WE
  gap: {uniform: [65.0, 110.0]}       # [m] ego rear axle to the stopped car's centre, 5-10 s
ego:
  route: [WE]
  position: $ego_start
  lane: 0
  speed: $ego_speed
actors:
  - {id: stopped_car, kind: parked, route: [WE], position: $ego_start + $gap, lane: 0}
