# h11 afternoon in the day room: residents move between tables and sofas, a few walk laps
# of the east service corridor; visitors arrive through the west service corridor.
description: >-
  Day room tables <-> sofas, laps of the east service corridor, visitors through the west
  service corridor.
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
waiting_sets:
  day_tables:         # around the day room's four tables
    positions: [[5.0, 49.5], [5.0, 51.5], [4.0, 50.5], [6.0, 50.5], [8.0, 52.0], [8.0, 54.0],
                [7.0, 53.0], [9.0, 53.0], [19.0, 52.0], [19.0, 54.0], [18.0, 53.0],
                [20.0, 53.0], [22.0, 49.5], [22.0, 51.5], [21.0, 50.5], [23.0, 50.5]]
    wait_s: 30
  sofas:
    positions: [[9.2, 54.7], [10.3, 54.7], [15.7, 54.7], [16.8, 54.7]]
    wait_s: 45
groups:
  - name: residents
    count: 6
    speed: {mean: 0.85, std: 0.1}
    interval_s: 4
    spawn: [13.0, 50.0]
    journey:
      kind: loop
      steps:
        - {wait: day_tables}
        - [13.0, 51.0]
        - {wait: sofas}
        - [13.0, 49.0]
  - name: walkers
    count: 3
    speed: {mean: 1.1, std: 0.1}
    interval_s: 10
    spawn: [24.8, 47.0]
    journey:
      kind: loop
      steps:
        - [24.8, 47.0]
        - [24.8, 15.0]
        - [20.0, 12.5]
        - [13.0, 12.5]
        - [13.0, 47.5]
        - [20.0, 49.0]
  - name: visitors
    count: 4
    speed: {mean: 1.2, std: 0.1}
    interval_s: 8
    spawn: [13.0, 2.2]
    journey:
      kind: path
      steps:
        - [13.0, 3.0]
        - [1.2, 13.0]
        - [1.2, 45.0]
        - {wait: day_tables}
        - [13.0, 30.0]
        - {waypoint: [13.0, 0.7], distance_m: 0.4}
