family: zebra_crossing
description: Urban two-way street with sidewalks and an unsignalised zebra crossing mid-block; pedestrians step onto it from both sides as the ego approaches, and an oncoming car stops for them.
tests: Giving way at a zebra, where pedestrians have priority without a signal, by slowing and stopping before the crossing until they have cleared the ego's lane, then moving off; an ego that keeps going hits a pedestrian.
duration: 15.0
network:
  plain:
    # a zebra just east of M: pedestrians have priority over both lanes (netconvert's crossing priority="true")
    crossings:
      - {node: M, edges: [ME, EM], priority: true, width: 4.0}
    nodes:
      - {id: W, x: 40.0, y: 0.0}
      - {id: M, x: 150.0, y: 0.0}
      - {id: E, x: 400.0, y: 0.0}
    edges:  # lane 0 of every edge is its sidewalk, the car lane is lane 1
      - {id: WM, from: W, to: M, speed: $limit, sidewalk: 2.0}
      - {id: MW, from: M, to: W, speed: $limit, sidewalk: 2.0}
      - {id: ME, from: M, to: E, speed: $limit, sidewalk: 2.0}
      - {id: EM, from: E, to: M, speed: $limit, sidewalk: 2.0}
parameters:
  limit: {uniform: [8.3, 11.1]}        # [m/s] 30-40 km/h
  ego_speed: {uniform: [6.5, 8.5]}
  ego_start: {uniform: [30.0, 45.0]}   # [m] along WM (~108 m): 59-74 m from the front bumper to the crossing
  # The walkers start 2 m before the end of their sidewalks; a near one is in the middle of the ego's lane about 5 s
  # after it departs. The first departs so that it is there when an ego driving at the mean of its start speed and
  # the limit would reach the crossing, give or take `offset`; the second follows it, the far one crosses the
  # oncoming lane first: the ego's lane is busy for 4-6 s.
  offset: {uniform: [-1.0, 0.5]}       # [s] > 0: the walker is later (still nearer the kerb when the ego arrives)
  second_lag: {uniform: [1.5, 2.5]}    # [s] the second near walker departs this much after the first
  far_shift: {uniform: [-1.0, 0.5]}    # [s] the far walker is in the ego's lane this much after the first near one
  oncoming_lag: {uniform: [0.0, 2.0]}  # [s] the oncoming car reaches the crossing this long after the first walker is mid-lane
ego:
  route: [WM, ME]
  position: $ego_start
  lane: 1
  speed: $ego_speed
actors:
  # from the ego's side: walk east on the south sidewalk (WM), cross at M, walk west on the north sidewalk (MW)
  - {id: walker_near, kind: pedestrian, route: [WM, MW], position: 106.0,
     depart: (104.0 - $ego_start) / (($ego_speed + $limit) / 2) - 5.0 + $offset}
  - {id: walker_second, kind: pedestrian, route: [WM, MW], position: 106.0,
     depart: (104.0 - $ego_start) / (($ego_speed + $limit) / 2) - 5.0 + $offset + $second_lag}
  # from the far side, already walking at t = 0: walks west on the north sidewalk (EM), crosses the oncoming lane and
  # then the ego's, at about the time the first near walker does, give or take `far_shift`; walks east on ME
  - {id: walker_far, kind: pedestrian, route: [EM, ME], depart: 0.0,
     position: 248.0 - 1.25 * ((104.0 - $ego_start) / (($ego_speed + $limit) / 2) + $offset + $far_shift - 5.5)}
  # an oncoming car at the limit, due at the crossing while the walkers are on it: SUMO gives way to them
  - {id: oncoming, kind: vehicle, route: [EM, MW], lane: 1, speed: $limit,
     position: 244.0 - $limit * ((104.0 - $ego_start) / (($ego_speed + $limit) / 2) + $offset + $oncoming_lag)}
