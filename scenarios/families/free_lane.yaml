family: free_lane
description: Straight two-lane road with oncoming traffic; the ego's lane is free, faster cars overtake in the left lane.
tests: Free-road cruising (reaching and holding the speed limit, lane keeping, smooth control) with traffic passing close in the adjacent lane.
duration: 20.0
network:
  plain:
    nodes:
      - {id: W, x: 0.0, y: 0.0}
      - {id: E, x: 800.0, y: 0.0}
    edges:
      - {id: WE, from: W, to: E, lanes: 2, speed: $limit}
      - {id: EW, from: E, to: W, lanes: 1, speed: $limit}  # oncoming carriageway
parameters:
  limit: {uniform: [13.0, 19.5]}           # [m/s] speed limit, ~47-70 km/h
  ego_speed: {uniform: [7.0, 13.0]}        # below the limit: the ego has to speed up
  overtake_rate: {uniform: [150.0, 600.0]} # [veh/h] on the left lane, from behind the ego
  oncoming_rate: {uniform: [200.0, 700.0]} # [veh/h]
  ego_start: {uniform: [40.0, 60.0]}
  oncoming_1: {uniform: [300.0, 450.0]}    # [m] along EW (it starts at x = 800): meets the ego in the first seconds
  oncoming_2: {uniform: [50.0, 200.0]}     # meets the ego towards the end
vehicle_types:
  - {id: fast, speed_factor: 1.2}           # overtakers, 20 % above the limit
ego:
  route: [WE]
  position: $ego_start
  lane: 0
  speed: $ego_speed
background:
  flows:
    - {id: overtakers, route: [WE], rate: $overtake_rate, type: fast, depart_lane: "1"}
    - {id: oncoming, route: [EW], rate: $oncoming_rate}
actors:  # oncoming cars already on the road at t = 0 (the oncoming flow only starts at E)
  - {id: oncoming_a, kind: vehicle, route: [EW], position: $oncoming_1, speed: $limit}
  - {id: oncoming_b, kind: vehicle, route: [EW], position: $oncoming_2, speed: $limit}
