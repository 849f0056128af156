family: braking_lead
description: Two-lane road; a lead car ahead of the ego brakes hard when the ego closes in.
tests: >-
  Longitudinal control under a sudden hard brake ahead (Euro NCAP CCRb); keeping a safe gap, no rear-end collision.
  PDM-Closed cannot pass by design: its IDM proposals brake at most 3 m/s^2 (NAVSIM's PDM-Closed) against a lead
  braking at 4-7 m/s^2 from 32-45 m, so it collides in every seed; SUMO's driver (expert) passes in every seed,
  so a planner that passes exists (simbench solvability).
duration: 15.0
network:
  plain:
    nodes:
      - {id: W, x: 0.0, y: 0.0}
      - {id: E, x: 600.0, y: 0.0}
    edges:
      - {id: WE, from: W, to: E, lanes: 2, speed: 16.7}
parameters:
  gap: {uniform: [32.0, 45.0]}      # [m] ego rear axle to the lead's centre (SUMO refuses to insert the lead much closer)
  lead_speed: {uniform: [9.0, 13.0]}
  decel: {uniform: [4.0, 7.0]}
  brake_time: {uniform: [3.0, 6.0]}
ego:
  route: [WE]
  position: 50.0
  lane: 0
  speed: 12.0
actors:
  - id: lead
    kind: vehicle
    route: [WE]
    position: $gap + 50.0
    lane: 0
    speed: $lead_speed
    events:
      - when: {time: $brake_time}
        do: {kind: brake, speed: 0.0, decel: $decel}
