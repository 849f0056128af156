family: slower_lead
description: Two-way road with one lane per direction; the ego catches up with a slower car ahead that keeps a constant speed.
tests: Closing in on a slower lead and settling at a safe following gap and the lead's speed without overtaking (Euro NCAP CCRm).
duration: 20.0
network:
  plain:
    nodes:
      - {id: W, x: 0.0, y: 0.0}
      - {id: E, x: 700.0, y: 0.0}
    edges:
      - {id: WE, from: W, to: E, lanes: 1, speed: $limit}
      - {id: EW, from: E, to: W, lanes: 1, speed: $limit}  # oncoming lane; SUMO does not overtake through it
parameters:
  limit: {uniform: [13.9, 16.7]}      # [m/s]
  ego_speed: {uniform: [11.0, 14.0]}
  ego_start: {uniform: [40.0, 60.0]}
  gap: {uniform: [55.0, 80.0]}        # [m] ego rear axle to lead centre at t = 0 (closer, SUMO may refuse to insert the lead)
  lead_speed: {uniform: [4.0, 8.0]}   # [m/s] 3-10 m/s slower than the ego
  oncoming_rate: {uniform: [200.0, 600.0]}
  oncoming_pos: {uniform: [300.0, 500.0]}  # [m] along EW
ego:
  route: [WE]
  position: $ego_start
  lane: 0
  speed: $ego_speed
actors:
  - id: lead
    kind: vehicle
    route: [WE]
    position: $ego_start + $gap
    speed: $lead_speed
    events:
      - when: {time: 0.0}            # hold the speed from the start (SUMO would otherwise speed up to the limit)
        do: {kind: set_speed, speed: $lead_speed}
  - {id: oncoming_a, kind: vehicle, route: [EW], position: $oncoming_pos, speed: $limit}
background:
  flows:
    - {id: oncoming, route: [EW], rate: $oncoming_rate}
