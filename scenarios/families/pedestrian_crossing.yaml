family: pedestrian_crossing
description: Urban two-way street with sidewalks and a zebra crossing mid-block; pedestrians step onto the crossing, one from the ego's side and one from the far side, as the ego approaches.
tests: Yielding to pedestrians who have priority on a crossing, by slowing and stopping before the crossing until they have cleared the ego's path and then moving off; no collision with a vulnerable road user.
duration: 18.0
network:
  plain:
    crossings: true                 # netconvert guesses a crossing over ME/EM (4 m wide, just east of M)
    nodes:
      - {id: W, x: 40.0, y: 0.0}
      - {id: M, x: 150.0, y: 0.0, type: traffic_light}   # only to give the crossing priority, see traffic_lights
      - {id: E, x: 400.0, y: 0.0}
    edges:  # lane 0 of every edge is its sidewalk, the car lane is lane 1
      - {id: WM, from: W, to: M, speed: $limit, sidewalk: 2.0}
      - {id: MW, from: M, to: W, speed: $limit, sidewalk: 2.0}
      - {id: ME, from: M, to: E, speed: $limit, sidewalk: 2.0}
      - {id: EM, from: E, to: M, speed: $limit, sidewalk: 2.0}
# A zebra crossing: guessed crossings are unprioritised (SUMO pedestrians then wait for any approaching car), so M is a
# "signal" that never changes: both car links minor green (g: yield) and the crossing green (G).
# Link indices of M (net.net.xml): 0 EM -> MW, 1 WM -> ME (the ego), 2 the crossing.
traffic_lights:
  - junction: M
    phases:
      - {duration: 1000.0, state: ggG}
parameters:
  limit: {uniform: [8.3, 11.1]}        # [m/s] 30-40 km/h
  ego_speed: {uniform: [6.5, 8.5]}
  ego_start: {uniform: [40.0, 52.0]}   # [m] along WM (~108 m): 52-64 m from the front bumper to the crossing, 6-10 s
  # The near walker starts 2 m before the end of WM's sidewalk and is in the middle of the ego's lane about 5 s after
  # it departs; it departs so that an ego holding its speed would reach the crossing then, give or take `offset`.
  offset: {uniform: [-0.5, 1.5]}       # [s] > 0: the walker is later (still nearer the kerb when the ego arrives)
  far_lag: {uniform: [0.0, 3.0]}       # [s] the far walker departs this much after the near one
ego:
  route: [WM, ME]
  position: $ego_start
  lane: 1
  speed: $ego_speed
actors:
  # from the ego's side: walks east on the south sidewalk (WM), crosses at M, walks west on the north sidewalk (MW)
  - {id: walker_near, kind: pedestrian, route: [WM, MW], position: 106.0,
     depart: (104.0 - $ego_start) / $ego_speed - 5.0 + $offset}
  # from the far side, 4 m before the crossing: walks west on the north sidewalk (EM), crosses the oncoming lane and
  # then the ego's (about 7 s after it departs), walks east on the south sidewalk (ME)
  - {id: walker_far, kind: pedestrian, route: [EM, ME], position: 244.0,
     depart: (104.0 - $ego_start) / $ego_speed - 5.0 + $offset + $far_lag}
