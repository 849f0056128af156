family: real_ingolstadt
description: >-
  Ingolstadt's inner ring near the Audi works (SUMO's Ingolstadt network, two signalised junctions with their own
  signal programmes); the ego's route runs between two fringe roads through at least two junctions with a turn,
  drawn per seed, with random-trip traffic that has filled the network for 60 s.
tests: >-
  Driving a real city route: following curved lanes, obeying the network's own signal programmes, turning at
  junctions as the navigation command says, and keeping to the lane among real traffic.
duration: 30.0
network:
  file: ../../maps/ingolstadt.net.xml.gz
parameters:
  ego_speed: {uniform: [6.0, 10.0]}
  ego_start: {uniform: [5.0, 15.0]}
ego:
  draw_route: {junctions: [2, 6], length: [150.0, 450.0], turn: true}
  position: $ego_start
  speed: $ego_speed
background:
  random_trips: {density: 400.0, end: 400.0, fringe_factor: 5.0, min_distance: 100.0}  # [veh/h/km of lane]
  warmup: 60.0
