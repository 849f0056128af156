family: cyclist
description: Urban two-way street, one lane each way; a cyclist rides on the carriageway ahead of the ego, much slower than the traffic, while oncoming cars and an oncoming cyclist pass close by.
tests: Closing in on a slow, narrow road user (a bicycle, 1.75 m x 0.65 m, 4-6.5 m/s) in the ego's lane, by slowing down in time and following it at a safe gap (the oncoming lane is busy); no rear-end collision with the cyclist.
duration: 15.0
network:
  plain:
    nodes:
      - {id: W, x: 0.0, y: 0.0}
      - {id: E, x: 600.0, y: 0.0}
    edges:
      - {id: WE, from: W, to: E, speed: $limit}
      - {id: EW, from: E, to: W, speed: $limit}   # oncoming lane
parameters:
  limit: {uniform: [11.0, 13.9]}          # [m/s] 40-50 km/h
  ego_speed: {uniform: [9.5, 12.5]}
  ego_start: {uniform: [40.0, 60.0]}
  # [s] an ego holding its speed reaches the cyclist about this long after the first 20 m of gap (SUMO will not
  # insert the cyclist nearer than a safe following gap)
  lead_time: {uniform: [3.0, 5.0]}
  cyclist_speed: {uniform: [4.0, 6.5]}    # [m/s] 14-23 km/h
  oncoming_cyclist: {uniform: [380.0, 470.0]}  # [m] along EW (it starts at x = 600): meets the ego in the first seconds
  oncoming_car: {uniform: [250.0, 350.0]}
  oncoming_rate: {uniform: [300.0, 700.0]}     # [veh/h]
ego:
  route: [WE]
  position: $ego_start
  lane: 0
  speed: $ego_speed
actors:
  # held at its speed (it does not dawdle: a scripted set_speed)
  - id: cyclist
    kind: bicycle
    route: [WE]
    position: $ego_start + 20.0 + $lead_time * ($ego_speed - $cyclist_speed)
    speed: $cyclist_speed
    events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $cyclist_speed}}]
  - {id: oncoming_cyclist, kind: bicycle, route: [EW], position: $oncoming_cyclist, speed: 5.0}
  - {id: oncoming_1, kind: vehicle, route: [EW], position: $oncoming_car, speed: $limit}
background:
  flows:
    - {id: oncoming, route: [EW], rate: $oncoming_rate}
