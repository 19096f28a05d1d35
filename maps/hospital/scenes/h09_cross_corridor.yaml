# h09 cross traffic: staff go back and forth between ward_2 (west) and ward_6 (east) across
# the central corridor; patients visit ward_3 beds from the waiting area.
description: >-
  Staff ward 2 <-> ward 6 across the corridor; patients waiting area <-> ward 3.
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
    wait_s: 30
  ward_2_beds:        # bedside, one position per bed
    positions: [[5.25, 23.4], [5.25, 25.2], [5.25, 27.0], [5.25, 28.8]]
    wait_s: 15
  ward_3_beds:        # bedside, one position per bed
    positions: [[5.25, 31.4], [5.25, 33.2], [5.25, 35.0], [5.25, 36.8]]
    wait_s: 15
  ward_6_beds:        # bedside, one position per bed
    positions: [[20.75, 23.4], [20.75, 25.2], [20.75, 27.0], [20.75, 28.8]]
    wait_s: 15
groups:
  - name: staff_2_6
    count: 6
    speed: {mean: 1.25, std: 0.15}
    interval_s: 3
    spawn: [13.0, 26.0]
    journey:
      kind: back_and_forth
      steps:
        - {wait: ward_2_beds}
        - [13.0, 26.0]
        - {wait: ward_6_beds}
  - name: patients
    count: 5
    speed: {mean: 1.0, std: 0.1}
    interval_s: 8
    spawn: [9.0, 11.0]
    journey:
      kind: loop
      steps:
        - {wait: waiting_area}
        - [12.4, 13.0]
        - {wait: ward_3_beds}
        - [13.6, 13.0]
