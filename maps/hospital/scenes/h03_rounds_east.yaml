# h03 ward rounds, east side, the other way round: doctors go north through the east service
# corridor, cross the day room and come south along the central corridor visiting wards 8-5.
# Nurses go back and forth between ward_6 and ward_7; patients wait in the waiting area.
description: >-
  Doctors' rounds of the east wards (east service corridor north, central corridor south);
  nurses ward 6 <-> ward 7; waiting patients.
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
  waiting_area:       # in front of the three rows of chairs
    positions: [[3.25, 5.35], [4.45, 5.35], [5.65, 5.35], [6.85, 5.35], [3.25, 7.35],
                [4.45, 7.35], [5.65, 7.35], [6.85, 7.35], [3.25, 9.35], [4.45, 9.35],
                [5.65, 9.35], [6.85, 9.35]]
    wait_s: 35
  ward_5_beds:        # bedside, one position per bed
    positions: [[20.75, 15.4], [20.75, 17.2], [20.75, 19.0], [20.75, 20.8]]
    wait_s: 12
  ward_6_beds:        # bedside, one position per bed
    positions: [[20.75, 23.4], [20.75, 25.2], [20.75, 27.0], [20.75, 28.8]]
    wait_s: 12
  ward_7_beds:        # bedside, one position per bed
    positions: [[20.75, 31.4], [20.75, 33.2], [20.75, 35.0], [20.75, 36.8]]
    wait_s: 12
  ward_8_beds:        # bedside, one position per bed
    positions: [[20.75, 39.4], [20.75, 41.2], [20.75, 43.0], [20.75, 44.8]]
    wait_s: 12
groups:
  - name: doctors
    count: 6
    speed: {mean: 1.25, std: 0.1}
    interval_s: 8
    spawn: [24.8, 12.0]
    journey:
      kind: loop
      steps:
        - [24.8, 12.0]
        - [24.8, 44.0]
        - [20.0, 48.0]
        - {wait: ward_8_beds}
        - {wait: ward_7_beds}
        - {wait: ward_6_beds}
        - {wait: ward_5_beds}
        - [13.6, 12.0]
  - name: nurses
    count: 4
    speed: {mean: 1.3, std: 0.1}
    start_s: 5
    interval_s: 4
    spawn: [13.0, 30.0]
    journey:
      kind: back_and_forth
      steps:
        - {wait: ward_6_beds}
        - [13.0, 30.0]
        - {wait: ward_7_beds}
  - name: patients
    count: 3
    speed: {mean: 0.95, std: 0.1}
    interval_s: 6
    spawn: [9.0, 10.5]
    journey:
      kind: loop
      steps:
        - {wait: waiting_area}
        - [9.0, 11.0]
        - [3.0, 11.5]
