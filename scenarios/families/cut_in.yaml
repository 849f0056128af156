family: cut_in
description: Two-lane one-way road; the ego overtakes in the left lane and a slower car in the right lane pulls out in front of it at short range.
tests: Reacting to a vehicle cutting into the ego's lane close ahead, braking in time to restore a safe gap without a collision or an unnecessarily harsh stop.
duration: 16.0
network:
  plain:
    nodes:
      - {id: W, x: 0.0, y: 0.0}
      - {id: E, x: 600.0, y: 0.0}
    edges:
      - {id: WE, from: W, to: E, lanes: 2, speed: $limit}
parameters:
  limit: {uniform: [13.9, 16.7]}     # [m/s]
  ego_speed: {uniform: [11.0, 14.0]}
  ego_start: {uniform: [40.0, 60.0]}
  lead: {uniform: [25.0, 45.0]}      # [m] ego rear axle to the cutter's centre at t = 0 (the cutter is in the right lane)
  cutter_speed: {uniform: [6.0, 9.5]}  # [m/s] slower than the ego, so the ego closes in
  trigger: {uniform: [13.0, 20.0]}   # [m] centre-to-centre distance at which it pulls out
  # [s] handed to SUMO's changeLane as the request's duration; SUMO (run without --lanechange.duration) still moves
  # the cutter across in a single 0.1 s step, so this does not stretch the manoeuvre itself
  change_time: {uniform: [1.5, 3.0]}
ego:
  route: [WE]
  position: $ego_start
  lane: 1                            # the left lane
  speed: $ego_speed
actors:
  - id: cutter
    kind: vehicle
    route: [WE]
    position: $ego_start + $lead
    lane: 0
    speed: $cutter_speed
    events:
      - when: {time: 0.0}
        do: {kind: set_speed, speed: $cutter_speed}
      - when: {distance: $trigger}
        do: {kind: cut_in, lane: 1, duration: $change_time}
