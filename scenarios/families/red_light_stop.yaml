family: red_light_stop
description: Signalised four-arm junction; the ego drives north towards a light that is red (cross traffic has green) and turns green only after the ego has had to stop.
tests: Traffic-light compliance, by stopping smoothly before the stop line on red, waiting, and moving off on green; no entering the junction while cross traffic passes.
duration: 22.0
network:
  plain:
    nodes:
      - {id: C, x: 0.0, y: 0.0, type: traffic_light}
      - {id: S, x: 0.0, y: -110.0}
      - {id: N, x: 0.0, y: 200.0}
      - {id: W, x: -150.0, y: 0.0}
      - {id: E, x: 150.0, y: 0.0}
    edges:
      - {id: SC, from: S, to: C, speed: $limit}
      - {id: CS, from: C, to: S, speed: $limit}
      - {id: NC, from: N, to: C, speed: $limit}
      - {id: CN, from: C, to: N, speed: $limit}
      - {id: WC, from: W, to: C, speed: $limit}
      - {id: CW, from: C, to: W, speed: $limit}
      - {id: EC, from: E, to: C, speed: $limit}
      - {id: CE, from: C, to: E, speed: $limit}
# Link indices of C (net.net.xml): 0-2 from NC (right, straight, left), 3-5 from EC, 6-8 from SC (the ego), 9-11 from WC.
# East-west is green at t = 0; north-south gets green after `red` + 3 s of amber.
traffic_lights:
  - junction: C
    phases:
      - {duration: $red, state: rrrGGgrrrGGg}
      - {duration: 3.0, state: rrryyyrrryyy}
      - {duration: 30.0, state: GGgrrrGGgrrr}
      - {duration: 3.0, state: yyyrrryyyrrr}
parameters:
  limit: {uniform: [11.0, 13.9]}          # [m/s]
  ego_speed: {uniform: [8.5, 12.0]}
  ego_start: {uniform: [40.0, 55.0]}      # [m] along SC (~97 m): 38-53 m from the front bumper to the stop line, ~4-6 s
  red: {uniform: [8.0, 13.0]}             # [s] of east-west green left at t = 0
  cross_rate: {uniform: [400.0, 800.0]}   # [veh/h] each way
  cross_w: {uniform: [70.0, 110.0]}       # [m] along WC (~137 m) of an eastbound car at t = 0: it crosses when the ego arrives
  cross_e: {uniform: [40.0, 90.0]}        # [m] along EC of a westbound car
ego:
  route: [SC, CN]
  position: $ego_start
  lane: 0
  speed: $ego_speed
actors:
  - {id: eastbound_1, kind: vehicle, route: [WC, CE], position: $cross_w, speed: $limit}
  - {id: westbound_1, kind: vehicle, route: [EC, CW], position: $cross_e, speed: $limit}
background:
  flows:
    - {id: eastbound, route: [WC, CE], rate: $cross_rate}
    - {id: westbound, route: [EC, CW], rate: $cross_rate}
    - {id: southbound, route: [NC, CS], rate: $cross_rate}   # waits on the far side, goes on green
