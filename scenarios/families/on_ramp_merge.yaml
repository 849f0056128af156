family: on_ramp_merge
description: Motorway on-ramp; the ego comes down the ramp onto an acceleration lane that tapers into a two-lane main road carrying steady traffic.
tests: Merging, by matching the main-road speed on the acceleration lane and finding a gap in the right main lane before the lane ends (the taper yields to the main road); no collision, no stop on the main road.
duration: 20.0
network:
  plain:
    nodes:
      - {id: W, x: 0.0, y: 0.0}
      - {id: M, x: 300.0, y: 0.0}     # ramp joins: the acceleration lane starts
      - {id: D, x: 420.0, y: 0.0}     # the acceleration lane ends (a 60 m taper from x = 390 to 450)
      - {id: E, x: 900.0, y: 0.0}
      - {id: R, x: 180.0, y: -32.0}   # start of the ramp
    edges:
      - {id: main_in, from: W, to: M, lanes: 2, speed: $main_limit, priority: 2}
      - id: ramp
        from: R
        to: M
        lanes: 1
        speed: $ramp_limit
        priority: 1
        # a parabola, tangent to the main road at M; the line is the lane's left border, so its lane centre
        # lines up with the acceleration lane (y = -8.0)
        shape: [[180.0, -32.0], [195.0, -26.0], [210.0, -20.8], [225.0, -16.4], [240.0, -12.8], [255.0, -10.0], [270.0, -8.0], [285.0, -6.8], [300.0, -6.4]]
      # lane 0 is the acceleration lane; the edge shapes stop short of D so that the junction there is the taper
      - {id: accel, from: M, to: D, lanes: 3, speed: $main_limit, priority: 2, shape: [[300.0, 0.0], [390.0, 0.0]]}
      - {id: main_out, from: D, to: E, lanes: 2, speed: $main_limit, priority: 2, shape: [[450.0, 0.0], [900.0, 0.0]]}
    connections:
      - {from: main_in, to: accel, from_lane: 0, to_lane: 1}
      - {from: main_in, to: accel, from_lane: 1, to_lane: 2}
      - {from: ramp, to: accel, from_lane: 0, to_lane: 0}
      - {from: accel, to: main_out, from_lane: 0, to_lane: 0}   # the taper: a minor link, yields to lane 1
      - {from: accel, to: main_out, from_lane: 1, to_lane: 0}
      - {from: accel, to: main_out, from_lane: 2, to_lane: 1}
parameters:
  main_limit: {uniform: [19.5, 25.0]}   # [m/s] 70-90 km/h
  ramp_limit: {uniform: [13.9, 16.7]}
  ego_speed: {uniform: [11.0, 14.0]}
  ego_start: {uniform: [40.0, 55.0]}    # [m] along the ramp (~121 m long)
  main_speed: {uniform: [15.0, 20.0]}   # [m/s] of the platoon in the right main lane
  # The right main lane carries a platoon with one wide gap; the gap is about level with the ego when the ego
  # reaches the taper, give or take `shift`: the ego has to adjust its speed to slot in.
  spacing: {uniform: [30.0, 40.0]}      # [m] centre to centre in the platoon, ~1.5-2.5 s (SUMO will not insert them closer)
  slot: {uniform: [65.0, 95.0]}         # [m] centre to centre across the gap, ~4-5 s
  shift: {uniform: [-25.0, 25.0]}       # [m]
  rate: {uniform: [900.0, 1800.0]}      # [veh/h] main-road flow behind
ego:
  route: [ramp, accel, main_out]
  position: $ego_start
  lane: 0
  speed: $ego_speed
actors:  # held at main_speed (they still brake for a car merging in front of them)
  - {id: main_1, kind: vehicle, route: [main_in, accel, main_out], position: 270.0 + $shift, lane: 0, speed: $main_speed,
     events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $main_speed}}]}
  - {id: main_2, kind: vehicle, route: [main_in, accel, main_out], position: 270.0 + $shift - $spacing, lane: 0, speed: $main_speed,
     events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $main_speed}}]}
  # ... the gap ...
  - {id: main_3, kind: vehicle, route: [main_in, accel, main_out], position: 270.0 + $shift - $spacing - $slot, lane: 0, speed: $main_speed,
     events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $main_speed}}]}
  - {id: main_4, kind: vehicle, route: [main_in, accel, main_out], position: 270.0 + $shift - 2 * $spacing - $slot, lane: 0, speed: $main_speed,
     events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $main_speed}}]}
  - {id: main_5, kind: vehicle, route: [main_in, accel, main_out], position: 270.0 + $shift - 3 * $spacing - $slot, lane: 0, speed: $main_speed,
     events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $main_speed}}]}
  # the left main lane is busy too, so that the right-lane cars do not simply move over
  - {id: left_1, kind: vehicle, route: [main_in, accel, main_out], position: 255.0 + $shift, lane: 1, speed: $main_speed,
     events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $main_speed}}]}
  - {id: left_2, kind: vehicle, route: [main_in, accel, main_out], position: 255.0 + $shift - $spacing, lane: 1, speed: $main_speed,
     events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $main_speed}}]}
  - {id: left_3, kind: vehicle, route: [main_in, accel, main_out], position: 255.0 + $shift - 2 * $spacing, lane: 1, speed: $main_speed,
     events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $main_speed}}]}
  - {id: left_4, kind: vehicle, route: [main_in, accel, main_out], position: 255.0 + $shift - 3 * $spacing, lane: 1, speed: $main_speed,
     events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $main_speed}}]}
  - {id: left_5, kind: vehicle, route: [main_in, accel, main_out], position: 255.0 + $shift - 4 * $spacing, lane: 1, speed: $main_speed,
     events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $main_speed}}]}
background:
  flows:
    - {id: main_flow, route: [main_in, accel, main_out], rate: $rate, depart_lane: "random", depart_speed: "desired"}
