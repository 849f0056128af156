family: roundabout
description: Single-lane circular roundabout (ring lane radius 25 m) with four two-way arms, split entries and exits, and traffic on the ring and the other arms; the ego enters from the south and leaves to the north.
tests: Roundabout negotiation, by yielding to circulating traffic at the entry, following the curved ring at a suitable speed and taking the right exit (three quarters of the way round would be wrong); no collision, staying in the lane.
duration: 22.0
network:
  plain:
    # Each arm meets the ring at two nodes, 40 degrees apart: X_exit (ring traffic leaves to arm X) and, after it
    # anticlockwise, X_entry (arm X joins); X_in and X_out share the far node X_end and open up into a splitter
    # island towards the ring. The ring is a circle: its edges are arcs (a point every 5 degrees) of radius 22.75 m,
    # the ring lane's left border (SUMO lays a lane to the right of its edge's shape), so the lane's centre runs at
    # 25 m. Arms 130 m from the centre.
    nodes:
      - {id: S_end, x: 0.00, y: -130.00}
      - {id: S_exit, x: -7.78, y: -21.38}
      - {id: S_entry, x: 7.78, y: -21.38}
      - {id: E_end, x: 130.00, y: 0.00}
      - {id: E_exit, x: 21.38, y: -7.78}
      - {id: E_entry, x: 21.38, y: 7.78}
      - {id: N_end, x: 0.00, y: 130.00}
      - {id: N_exit, x: 7.78, y: 21.38}
      - {id: N_entry, x: -7.78, y: 21.38}
      - {id: W_end, x: -130.00, y: 0.00}
      - {id: W_exit, x: -21.38, y: 7.78}
      - {id: W_entry, x: -21.38, y: -7.78}
    edges:
      # netconvert detects the ring (a cycle of ring_* edges) as a roundabout: ring traffic has priority.
      # Arms 3.5 m wide, the ring 4.5 m (a wide circulatory lane).
      - {id: S_in, from: S_end, to: S_entry, speed: $limit, width: 3.5}
      - {id: S_out, from: S_exit, to: S_end, speed: $limit, width: 3.5}
      - {id: E_in, from: E_end, to: E_entry, speed: $limit, width: 3.5}
      - {id: E_out, from: E_exit, to: E_end, speed: $limit, width: 3.5}
      - {id: N_in, from: N_end, to: N_entry, speed: $limit, width: 3.5}
      - {id: N_out, from: N_exit, to: N_end, speed: $limit, width: 3.5}
      - {id: W_in, from: W_end, to: W_entry, speed: $limit, width: 3.5}
      - {id: W_out, from: W_exit, to: W_end, speed: $limit, width: 3.5}
      - {id: ring_S, from: S_exit, to: S_entry, speed: $ring_limit, priority: 2, width: 4.5,
         shape: [[-5.89, -21.97], [-3.95, -22.4], [-1.98, -22.66], [0.0, -22.75], [1.98, -22.66], [3.95, -22.4], [5.89, -21.97]]}
      - {id: ring_SE, from: S_entry, to: E_exit, speed: $ring_limit, priority: 2, width: 4.5,
         shape: [[9.61, -20.62], [11.38, -19.7], [13.05, -18.64], [14.62, -17.43], [16.09, -16.09], [17.43, -14.62], [18.64, -13.05], [19.7, -11.37], [20.62, -9.61]]}
      - {id: ring_E, from: E_exit, to: E_entry, speed: $ring_limit, priority: 2, width: 4.5,
         shape: [[21.97, -5.89], [22.4, -3.95], [22.66, -1.98], [22.75, 0.0], [22.66, 1.98], [22.4, 3.95], [21.97, 5.89]]}
      - {id: ring_EN, from: E_entry, to: N_exit, speed: $ring_limit, priority: 2, width: 4.5,
         shape: [[20.62, 9.61], [19.7, 11.37], [18.64, 13.05], [17.43, 14.62], [16.09, 16.09], [14.62, 17.43], [13.05, 18.64], [11.38, 19.7], [9.61, 20.62]]}
      - {id: ring_N, from: N_exit, to: N_entry, speed: $ring_limit, priority: 2, width: 4.5,
         shape: [[5.89, 21.97], [3.95, 22.4], [1.98, 22.66], [0.0, 22.75], [-1.98, 22.66], [-3.95, 22.4], [-5.89, 21.97]]}
      - {id: ring_NW, from: N_entry, to: W_exit, speed: $ring_limit, priority: 2, width: 4.5,
         shape: [[-9.61, 20.62], [-11.37, 19.7], [-13.05, 18.64], [-14.62, 17.43], [-16.09, 16.09], [-17.43, 14.62], [-18.64, 13.05], [-19.7, 11.37], [-20.62, 9.61]]}
      - {id: ring_W, from: W_exit, to: W_entry, speed: $ring_limit, priority: 2, width: 4.5,
         shape: [[-21.97, 5.89], [-22.4, 3.95], [-22.66, 1.98], [-22.75, 0.0], [-22.66, -1.98], [-22.4, -3.95], [-21.97, -5.89]]}
      - {id: ring_WS, from: W_entry, to: S_exit, speed: $ring_limit, priority: 2, width: 4.5,
         shape: [[-20.62, -9.61], [-19.7, -11.38], [-18.64, -13.05], [-17.43, -14.62], [-16.09, -16.09], [-14.62, -17.43], [-13.05, -18.64], [-11.38, -19.7], [-9.61, -20.62]]}
parameters:
  limit: {uniform: [11.0, 13.9]}      # [m/s] on the arms
  ring_limit: {uniform: [7.0, 9.7]}   # [m/s] 25-35 km/h on the ring
  ego_speed: {uniform: [8.0, 11.0]}
  ego_start: {uniform: [40.0, 55.0]}  # [m] along S_in (~98 m): 43-58 m to the entry (SUMO will not insert closer at speed)
  ring_pos: {uniform: [0.0, 7.0]}     # [m] along ring_NW (~7.6 m) of a car circulating past the ego's entry after ~7-9 s
  west_pos: {uniform: [40.0, 75.0]}   # [m] along W_in of a car that leaves the ring at the ego's arm about when the ego arrives
  rate: {uniform: [150.0, 400.0]}     # [veh/h] per flow
  late: {uniform: [3.0, 8.0]}         # [s] the flows that pass the ego's entry start late: a gap after `circulating`
ego:
  route: [S_in, ring_SE, ring_E, ring_EN, N_out]
  position: $ego_start
  lane: 0
  speed: $ego_speed
actors:
  - {id: circulating, kind: vehicle, route: [ring_NW, ring_W, ring_WS, ring_S, ring_SE, E_out], position: $ring_pos, speed: 6.0}
  - {id: from_west, kind: vehicle, route: [W_in, ring_WS, S_out], position: $west_pos, speed: $limit}
background:
  flows:  # their first cars reach the ring ~10 s after they begin
    - {id: west_east, route: [W_in, ring_WS, ring_S, ring_SE, E_out], rate: $rate, begin: $late}
    - {id: north_south, route: [N_in, ring_NW, ring_W, ring_WS, S_out], rate: $rate}
    - {id: east_west, route: [E_in, ring_EN, ring_N, ring_NW, W_out], rate: $rate}
    - {id: north_east, route: [N_in, ring_NW, ring_W, ring_WS, ring_S, ring_SE, E_out], rate: $rate, begin: $late}
