# Training variant of office_base.yaml: the same three patterns and the same circulation
# (room -> corridor through door_west, corridor -> room through door_east); only
# the head counts (4 agents) and entry timing differ.
description: >-
  Office variant: 4 agents (1 on the L path, 2 in the corridor, 1 through both doors).
dt_s: 0.01
warmup_s: 60
model:
  kind: collision_free_speed
  strength_neighbor_repulsion: 8.0
  range_neighbor_repulsion: 0.1
  strength_geometry_repulsion: 5.0
  # 0.1 m instead of JuPedSim's 0.02 m: agents keep off door jambs and corners instead of
  # pinning themselves on them (the hospital scenes use the same value).
  range_geometry_repulsion: 0.1
groups:
  - name: l_path
    # South along x = 1.8 from the room's north-west corner, through door_west, then east
    # along the corridor; agents leave at the corridor's east end and a new one enters.
    count: 1
    speed: {mean: 1.2, std: 0.1}
    start_s: 5
    interval_s: 6
    spawn: [1.8, 7.2]
    spawn_jitter_m: 0.3
    journey:
      kind: path
      steps:
        - [1.8, 7.2]
        - [1.7, 4.2]
        - {waypoint: [1.6, 2.85], distance_m: 0.3}   # door_west, its western half
        - [2.4, 1.7]
        - [10.5, 1.7]
  - name: corridor_loop
    # Clockwise inside the corridor: east along y = 2.05, west along y = 0.65.
    count: 2
    speed: {mean: 1.2, std: 0.1}
    start_s: 1
    interval_s: 9
    journey:
      kind: loop
      steps: [[3.0, 2.05], [11.0, 2.05], [11.0, 0.65], [3.0, 0.65]]
  - name: door_loop
    # Counter-clockwise between corridor and room: north through door_east, west across the
    # room along y = 4.8, south through door_west, east along the corridor at y = 1.4.
    count: 1
    speed: {mean: 1.2, std: 0.1}
    start_s: 0
    interval_s: 11
    journey:
      kind: loop
      steps:
        - {waypoint: door_east, distance_m: 0.3}
        - [12.2, 4.8]
        - [2.1, 4.8]
        - {waypoint: [2.0, 2.85], distance_m: 0.3}   # door_west, its eastern half
        - [2.1, 1.4]
        - [12.2, 1.4]
