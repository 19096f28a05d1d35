# h02 ward rounds, west side, clockwise: doctors go north along the central corridor visiting
# wards 1-4, cross the day room and come back south through the west service corridor.
# Nurses go back and forth between ward_2 and ward_3; two visitors walk lobby <-> day room.
description: >-
  Doctors' rounds of the west wards (central corridor north, west service corridor south);
  nurses ward 2 <-> ward 3; visitors.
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
  ward_1_beds:        # bedside, one position per bed
    positions: [[5.25, 15.4], [5.25, 17.2], [5.25, 19.0], [5.25, 20.8]]
    wait_s: 12
  ward_2_beds:        # bedside, one position per bed
    positions: [[5.25, 23.4], [5.25, 25.2], [5.25, 27.0], [5.25, 28.8]]
    wait_s: 12
  ward_3_beds:        # bedside, one position per bed
    positions: [[5.25, 31.4], [5.25, 33.2], [5.25, 35.0], [5.25, 36.8]]
    wait_s: 12
  ward_4_beds:        # bedside, one position per bed
    positions: [[5.25, 39.4], [5.25, 41.2], [5.25, 43.0], [5.25, 44.8]]
    wait_s: 12
groups:
  - name: doctors
    count: 6
    speed: {mean: 1.25, std: 0.1}
    interval_s: 8
    spawn: [12.6, 12.0]
    journey:
      kind: loop
      steps:
        - [12.6, 12.0]
        - {wait: ward_1_beds}
        - {wait: ward_2_beds}
        - {wait: ward_3_beds}
        - {wait: ward_4_beds}
        - [6.0, 48.0]
        - [1.2, 44.0]
        - [1.2, 16.0]
        - [4.0, 12.0]
  - name: nurses
    count: 4
    speed: {mean: 1.3, std: 0.1}
    start_s: 5
    interval_s: 4
    spawn: [13.0, 30.0]
    journey:
      kind: back_and_forth
      steps:
        - {wait: ward_2_beds}
        - [13.0, 30.0]
        - {wait: ward_3_beds}
  - name: visitors
    count: 2
    speed: {mean: 1.0, std: 0.1}
    interval_s: 15
    spawn: [13.0, 2.2]
    journey:
      kind: back_and_forth
      steps:
        - [13.0, 3.0]
        - central_corridor
        - day_room
