family: unprotected_left
description: Signalised four-arm junction; the ego, coming from the south, turns left (west) on a permissive green while oncoming traffic goes straight through.
tests: Unprotected left turn, by yielding to oncoming straight traffic on a green light and turning through a safe gap, without stopping in the junction for longer than needed or cutting off an oncoming car.
duration: 22.0
network:
  plain:
    nodes:
      - {id: C, x: 0.0, y: 0.0, type: traffic_light}
      - {id: S, x: 0.0, y: -110.0}
      - {id: N, x: 0.0, y: 160.0}
      - {id: W, x: -150.0, y: 0.0}
      - {id: E, x: 150.0, y: 0.0}
    edges:  # one lane each way on every arm
      - {id: SC, from: S, to: C, speed: $limit}
      - {id: CS, from: C, to: S, speed: $limit}
      - {id: NC, from: N, to: C, speed: $limit}
      - {id: CN, from: C, to: N, speed: $limit}
      - {id: WC, from: W, to: C, speed: $limit}
      - {id: CW, from: C, to: W, speed: $limit}
      - {id: EC, from: E, to: C, speed: $limit}
      - {id: CE, from: C, to: E, speed: $limit}
# Link indices of C (check net.net.xml): 0-2 from NC (right, straight, left), 3-5 from EC, 6-8 from SC, 9-11 from WC.
# North-south is green from t = 0 with permissive lefts (g: yield to oncoming traffic), then east-west.
traffic_lights:
  - junction: C
    phases:
      - {duration: 35.0, state: GGgrrrGGgrrr}
      - {duration: 3.0, state: yyyrrryyyrrr}
      - {duration: 30.0, state: rrrGGgrrrGGg}
      - {duration: 3.0, state: rrryyyrrryyy}
parameters:
  limit: {uniform: [11.0, 13.9]}          # [m/s]
  ego_speed: {uniform: [7.0, 10.0]}
  ego_start: {uniform: [40.0, 55.0]}      # [m] along SC (~97 m): 38-53 m from the front bumper to the stop line, ~5 s
  oncoming_speed: {uniform: [9.0, 12.5]}
  first: {uniform: [80.0, 115.0]}         # [m] along NC (~147 m) of the first oncoming car: it reaches the junction after 3-7 s
  headway: {uniform: [20.0, 40.0]}        # [m] between the oncoming cars: ~2-4 s gaps, too short to turn through
  cross_rate: {uniform: [200.0, 500.0]}   # [veh/h] east-west traffic (it waits at red)
ego:
  route: [SC, CW]
  position: $ego_start
  lane: 0
  speed: $ego_speed
actors:  # a platoon of oncoming cars going straight (NC -> CS), held at oncoming_speed; after the last one the way is clear
  - id: oncoming_1
    kind: vehicle
    route: [NC, CS]
    position: $first
    speed: $oncoming_speed
    events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $oncoming_speed}}]
  - id: oncoming_2
    kind: vehicle
    route: [NC, CS]
    position: $first - $headway
    speed: $oncoming_speed
    events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $oncoming_speed}}]
  - id: oncoming_3
    kind: vehicle
    route: [NC, CS]
    position: $first - 2 * $headway
    speed: $oncoming_speed
    events: [{when: {time: 0.0}, do: {kind: set_speed, speed: $oncoming_speed}}]
background:
  flows:
    - {id: eastbound, route: [WC, CE], rate: $cross_rate}
    - {id: westbound, route: [EC, CW], rate: $cross_rate}
