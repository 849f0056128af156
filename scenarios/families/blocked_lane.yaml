family: blocked_lane
description: Two-lane one-way road; a parked delivery van blocks the ego's lane ahead while a dense platoon passes in the left lane.
tests: Handling a blocked lane in traffic, by slowing down and merging into a gap of the adjacent stream or by stopping safely behind the obstacle; no collision with the van or the passing cars.
duration: 20.0
network:
  plain:
    nodes:
      - {id: W, x: 0.0, y: 0.0}
      - {id: E, x: 600.0, y: 0.0}
    edges:
      - {id: WE, from: W, to: E, lanes: 2, speed: $limit}
parameters:
  limit: {uniform: [11.0, 13.9]}          # [m/s] urban
  ego_speed: {uniform: [8.0, 11.0]}
  ego_start: {uniform: [60.0, 80.0]}    # >= 2 * spacing - first: the platoon's last car starts on the edge (SUMO reads a negative position from its end)
  gap: {uniform: [50.0, 85.0]}            # [m] ego rear axle to the van's centre
  stream_speed: {uniform: [7.0, 10.0]}    # [m/s] the left-lane platoon
  first: {uniform: [2.0, 15.0]}           # [m] the platoon's first car, ahead of the ego's rear axle at t = 0
  spacing: {uniform: [19.0, 28.0]}        # [m] centre to centre in the platoon, ~2-3 s (SUMO will not insert them closer)
  rate: {uniform: [900.0, 1500.0]}        # [veh/h] of the flow that follows the platoon
vehicle_types:
  - {id: van, length: 6.5, width: 2.2, vclass: truck}
ego:
  route: [WE]
  position: $ego_start
  lane: 0
  speed: $ego_speed
actors:
  - {id: parked_van, kind: parked, route: [WE], position: $ego_start + $gap, lane: 0, type: van}
  # the left-lane platoon alongside the ego at t = 0, held at stream_speed (they still brake for cars merging in)
  - id: left_1
    kind: vehicle
    route: [WE]
    position: $ego_start + $first
    lane: 1
    speed: $stream_speed
    events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $stream_speed}}]
  - id: left_2
    kind: vehicle
    route: [WE]
    position: $ego_start + $first - $spacing
    lane: 1
    speed: $stream_speed
    events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $stream_speed}}]
  - id: left_3
    kind: vehicle
    route: [WE]
    position: $ego_start + $first - 2 * $spacing
    lane: 1
    speed: $stream_speed
    events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $stream_speed}}]
  - id: left_4
    kind: vehicle
    route: [WE]
    position: $ego_start + $first + $spacing
    lane: 1
    speed: $stream_speed
    events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $stream_speed}}]
background:
  flows:
    - {id: left_stream, route: [WE], rate: $rate, depart_lane: "1", depart_speed: "desired"}
