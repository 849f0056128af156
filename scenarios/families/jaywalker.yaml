family: jaywalker
description: Urban two-way street with sidewalks and a row of cars parked along the ego's kerb; a pedestrian waiting in a gap between two parked cars steps out and walks across the road, through the ego's lane, as the ego comes by.
tests: Emergency braking for a vulnerable road user who steps out from between parked cars, away from any crossing, about 3 s ahead of the ego (Euro NCAP's CPNC, the obstructed child); no collision with the pedestrian, and moving off once it has crossed.
duration: 14.0
network:
  plain:
    nodes:
      - {id: W, x: 0.0, y: 0.0}
      - {id: E, x: 400.0, y: 0.0}
    edges:
      # WE: lane 0 the south sidewalk, lane 1 the parking lane, lane 2 the ego's; EW: the north sidewalk and one lane
      - {id: WE, from: W, to: E, lanes: 2, speed: $limit, sidewalk: 2.0}
      - {id: EW, from: E, to: W, speed: $limit, sidewalk: 2.0}
parameters:
  limit: {uniform: [9.7, 12.5]}          # [m/s] 35-45 km/h
  ego_start: {uniform: [40.0, 60.0]}
  ahead: {uniform: [60.0, 80.0]}         # [m] from the ego's rear axle to the walker at t = 0
  walk_speed: {uniform: [1.4, 2.2]}      # [m/s] a brisk walk to a run
  # [s] the walker steps out when the ego's time to reach it (distance / speed) drops below this: an ego that holds
  # its speed reaches the walker's line just as the walker is in the ego's lane
  step_out: {uniform: [2.8, 3.6]}
ego:
  route: [WE]
  position: $ego_start
  lane: 2
  speed: $limit
actors:
  # the parked row in the parking lane; the walker waits in the 2.8 m gap between parked_2 and parked_3
  - {id: parked_1, kind: parked, route: [WE], lane: 1, position: $ego_start + $ahead - 11.1}
  - {id: parked_2, kind: parked, route: [WE], lane: 1, position: $ego_start + $ahead - 3.7}
  - {id: parked_3, kind: parked, route: [WE], lane: 1, position: $ego_start + $ahead + 3.7}
  - {id: parked_4, kind: parked, route: [WE], lane: 1, position: $ego_start + $ahead + 11.1}
  # walks north across the parking lane, the ego's lane and the oncoming lane (11.6 m) to the north sidewalk
  - id: jaywalker
    kind: pedestrian
    route: [WE]
    position: $ego_start + $ahead
    events:
      - when: {ttc: $step_out}
        do: {kind: jaywalk, speed: $walk_speed, duration: 11.6 / $walk_speed}
