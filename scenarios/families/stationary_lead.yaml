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
  gap: {uniform: [65.0, 110.0]}       # [m] ego rear axle to the stopped car's centre, 5-10 s (raised below where SUMO would refuse it)
ego:
  route: [WE]
  position: $ego_start
  lane: 0
  speed: $ego_speed
actors:
  # SUMO inserts a standing car only beyond the ego's IDM secure gap, s0 + v T + v^2 / (2 sqrt(a b)) = 2 + 1.2 v +
  # v^2 / 4.58 m bumper to bumper, + 6.4 m from the ego's rear axle to the car's centre, + 3 m of margin (seed 37:
  # 65.2 m at 13.8 m/s was refused); the max binds in seed 37 only of seeds 0-49 and 1000-1009.
  - {id: stopped_car, kind: parked, route: [WE], position: '$ego_start + max($gap, 11.4 + 1.2 * $ego_speed + $ego_speed * $ego_speed / 4.58)', lane: 0}
