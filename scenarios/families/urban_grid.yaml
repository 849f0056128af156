family: urban_grid
description: Four-by-four grid of signalised city blocks (two lanes each way) with random background traffic; the ego drives north for two blocks and turns right.
tests: Urban driving in dense mixed traffic, by following the route through two signalised junctions (straight on, then a right turn) while handling queues, cars turning or pulling out in front and cross traffic, and keeping to the lane.
duration: 22.0
network:
  # netgenerate names the nodes A0 .. D3 (letter: column from the west, digit: row from the south) and the edges
  # after their end nodes (B0B1: from B0 north to B1). Lane 0 of each edge goes straight or right, lane 1 straight
  # or left. Every inner junction and fringe junction with three arms gets netconvert's default program: north-south
  # green for the first 42 s, then east-west.
  grid: {number: 4, length: $block, lanes: 2, speed: $limit, traffic_lights: true}
parameters:
  block: {uniform: [120.0, 150.0]}     # [m] between junction centres
  limit: {uniform: [11.1, 13.9]}       # [m/s] 40-50 km/h
  ego_speed: {uniform: [7.0, 11.0]}
  ego_start: {uniform: [40.0, 60.0]}   # [m] along B0B1
  period: {uniform: [0.3, 0.8]}        # [s] between random trips: 30-80 cars over the 25 s
ego:
  route: [B0B1, B1B2, B2C2]            # north through B1 (green), right at B2 (green) towards C2
  position: $ego_start
  lane: 0
  speed: $ego_speed
background:
  random_trips: {period: $period, end: 25.0}
