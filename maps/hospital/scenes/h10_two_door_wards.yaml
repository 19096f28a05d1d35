# h10 one-way wards: nurses enter the two-door wards (1, 3, 6, 8) by their south door, visit
# the beds and leave by the north door, working their way north; they return south through
# the service corridors.
description: >-
  One-way circulation through the two-door wards 1, 3 (west team) and 6, 8 (east team).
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
  ward_1_beds:        # bedside, one position per bed
    positions: [[5.25, 15.4], [5.25, 17.2], [5.25, 19.0], [5.25, 20.8]]
    wait_s: 10
  ward_3_beds:        # bedside, one position per bed
    positions: [[5.25, 31.4], [5.25, 33.2], [5.25, 35.0], [5.25, 36.8]]
    wait_s: 10
  ward_6_beds:        # bedside, one position per bed
    positions: [[20.75, 23.4], [20.75, 25.2], [20.75, 27.0], [20.75, 28.8]]
    wait_s: 10
  ward_8_beds:        # bedside, one position per bed
    positions: [[20.75, 39.4], [20.75, 41.2], [20.75, 43.0], [20.75, 44.8]]
    wait_s: 10
groups:
  - name: west_team
    count: 6
    speed: {mean: 1.2, std: 0.15}
    interval_s: 6
    spawn: [12.4, 12.0]
    journey:
      kind: loop
      steps:
        - [12.4, 12.0]
        - {waypoint: ward_1_door_1, distance_m: 0.4}
        - {wait: ward_1_beds}
        - {waypoint: ward_1_door_2, distance_m: 0.4}
        - {waypoint: ward_3_door_1, distance_m: 0.4}
        - {wait: ward_3_beds}
        - {waypoint: ward_3_door_2, distance_m: 0.4}
        - [12.4, 47.0]
        - [1.2, 44.0]
        - [1.2, 16.0]
        - [6.0, 12.0]
  - name: east_team
    count: 6
    speed: {mean: 1.2, std: 0.15}
    start_s: 3
    interval_s: 6
    spawn: [13.6, 12.0]
    journey:
      kind: loop
      steps:
        - [13.6, 12.0]
        - {waypoint: ward_6_door_1, distance_m: 0.4}
        - {wait: ward_6_beds}
        - {waypoint: ward_6_door_2, distance_m: 0.4}
        - {waypoint: ward_8_door_1, distance_m: 0.4}
        - {wait: ward_8_beds}
        - {waypoint: ward_8_door_2, distance_m: 0.4}
        - [13.6, 47.0]
        - [24.8, 44.0]
        - [24.8, 16.0]
        - [20.0, 12.0]
