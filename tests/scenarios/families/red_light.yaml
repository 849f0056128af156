family: red_light
description: A four-arm signalised junction without other traffic; the ego drives north towards a light that stays red for the whole run (test fixture).
tests: PDM-Closed stops at a red light; constant velocity runs it.
duration: 12.0
network:
  plain:
    nodes:
      - {id: C, x: 0.0, y: 0.0, type: traffic_light}
      - {id: S, x: 0.0, y: -150.0}
      - {id: N, x: 0.0, y: 150.0}
      - {id: W, x: -150.0, y: 0.0}
      - {id: E, x: 150.0, y: 0.0}
    edges:
      - {id: SC, from: S, to: C, speed: 13.9}
      - {id: CS, from: C, to: S, speed: 13.9}
      - {id: NC, from: N, to: C, speed: 13.9}
      - {id: CN, from: C, to: N, speed: 13.9}
      - {id: WC, from: W, to: C, speed: 13.9}
      - {id: CW, from: C, to: W, speed: 13.9}
      - {id: EC, from: E, to: C, speed: 13.9}
      - {id: CE, from: C, to: E, speed: 13.9}
# Link indices of C (net.net.xml): 0-2 from NC, 3-5 from EC, 6-8 from SC (the ego), 9-11 from WC.
traffic_lights:
  - junction: C
    phases:
      - {duration: 100.0, state: GGgGGgrrrGGg}
      - {duration: 10.0, state: GGgGGgGGgGGg}
ego: {route: [SC, CN], position: 60.0, lane: 0, speed: 10.0}
