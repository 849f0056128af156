family: real_berlin_adlershof
description: >-
  Berlin Adlershof and Johannisthal (an OpenStreetMap import by SUMO's osmWebWizard, 2.6 x 3.3 km, 21 signalised junctions with the signal programmes netconvert guessed from OSM's signal tags); the ego's route runs from a road entering the network to one leaving it, through at least two junctions
  with a turn, drawn per seed, among random-trip traffic that has filled the network for 60 s.
tests: >-
  Driving a real route: following the real lane geometry, obeying the signals where there are any, turning at
  junctions as the navigation command says, yielding where the road has no priority, among real traffic.
duration: 30.0
network:
  file: ../../maps/berlin_adlershof.net.xml.gz
parameters:
  ego_speed: {uniform: [6.0, 10.0]}
  ego_start: {uniform: [5.0, 15.0]}
ego:
  draw_route: {junctions: [2, 8], length: [200.0, 500.0], turn: true}
  position: $ego_start
  speed: $ego_speed
background:
  random_trips: {density: 150.0, end: 400.0, fringe_factor: 5.0, min_distance: 100.0}  # [veh/h/km of lane]
  warmup: 60.0
