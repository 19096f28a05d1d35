# h05 porters' circuit, clockwise around the whole floor: north through the west service
# corridor, east across the day room, south through the east service corridor, west across
# the lobby. A few staff walk the central corridor southwards.
description: >-
  Clockwise circuit through both service corridors; staff southbound in the central corridor.
dt_s: 0.01
warmup_s: 120
model:
  kind: collision_free_speed
  strength_neighbor_repulsion: 8.0
  range_neighbor_repulsion: 0.1
  strength_geometry_repulsion: 5.0
  # 0.1 m instead of JuPedSim's 0.02 m: agents keep off door jambs and chair corners
  # instead of pinning themselves on them (stalls 7 % -> < 1 % of walking time).
  range_geometry_repulsion: 0.1
groups:
  - name: porters
    count: 9
    speed: {mean: 1.3, std: 0.15}
    interval_s: 5
    spawn: [1.2, 12.0]
    journey:
      kind: loop
      steps:
        - [1.2, 12.0]
        - [1.2, 46.0]
        - [12.0, 49.0]
        - [24.8, 46.0]
        - [24.8, 12.0]
        - [13.0, 11.0]
  - name: staff
    count: 4
    speed: {mean: 1.2, std: 0.1}
    start_s: 3
    interval_s: 7
    spawn: [13.0, 48.0]
    journey:
      kind: path
      steps:
        - [13.0, 48.0]
        - [13.0, 30.0]
        - {waypoint: [13.0, 13.0], distance_m: 0.5}
