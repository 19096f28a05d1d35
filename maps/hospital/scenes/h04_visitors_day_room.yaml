# h04 visiting hours: visitors come in, walk up the central corridor to the day room, sit at
# a table and leave the same way (two-way traffic in the central corridor); day-room staff
# circle the room.
description: >-
  Visitors: entrance -> day room tables -> out via the central corridor; staff circling the
  day room.
dt_s: 0.01
warmup_s: 90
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
    wait_s: 35
groups:
  - name: visitors
    count: 10
    speed: {mean: 1.15, std: 0.15}
    interval_s: 5
    spawn: [13.0, 2.2]
    journey:
      kind: path
      steps:
        - [13.0, 3.0]
        - [13.0, 30.0]
        - {wait: day_tables}
        - [13.0, 30.0]
        - {waypoint: [13.0, 0.7], distance_m: 0.4}
  - name: staff
    count: 3
    speed: {mean: 1.2, std: 0.1}
    interval_s: 6
    spawn: [13.0, 48.5]
    journey:
      kind: loop
      steps:
        - [13.0, 48.5]
        - [24.0, 48.0]
        - [24.0, 54.0]
        - [13.0, 53.8]
        - [2.0, 54.0]
        - [2.0, 48.0]
