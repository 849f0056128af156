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
  below_limit: {uniform: [0.0, 1.5]} # [m/s] the ego starts this much below the limit
  slower: {uniform: [2.0, 4.5]}      # [m/s] the cutter is this much slower than the ego's start, so the ego closes in
  ego_start: {uniform: [40.0, 60.0]}
  # [s] the cutter moves sideways from its lane centre to the ego's over change_time, at a constant speed
  # (SUMO's continuous lane change); a policy sees it enter the ego's lane well before it is across
  change_time: {uniform: [2.0, 3.5]}
  # [m] the bumper gap left ahead of an ego still at the limit when the cutter is across: the cutter
  # pulls out when the ego, closing at the limit, would be margin behind it at the end of the change
  margin: {uniform: [2.0, 8.0]}
  approach: {uniform: [1.5, 4.0]}    # [s] from t = 0 to the pull-out, for an ego that holds its speed
ego:
  route: [WE]
  position: $ego_start
  lane: 1                            # the left lane
  speed: $limit - $below_limit
actors:
  # The distance trigger is measured from the ego's box centre to the cutter's front bumper: 2.59 m (centre
  # to front, Pacifica) + 4.6 m (the cutter's length, a car) + the closing at the limit over change_time + margin.
  # It starts that far ahead (less 0.84 m: the ego's rear axle to its centre, the cutter's centre to its front)
  # plus `approach` s of closing at the ego's starting speed.
  - id: cutter
    kind: vehicle
    route: [WE]
    position: $ego_start + 6.35 + ($below_limit + $slower) * $change_time + $margin + $slower * $approach
    lane: 0
    speed: $limit - $below_limit - $slower
    events:
      - when: {time: 0.0}
        do: {kind: set_speed, speed: $limit - $below_limit - $slower}
      - when: {distance: 7.19 + ($below_limit + $slower) * $change_time + $margin}
        do: {kind: cut_in, lane: 1, duration: $change_time}
