# h07 patients are called from the waiting area to the west wards: each waits, walks to a
# bed in ward_2 or ward_4, stays, and leaves through the entrance. Nurses walk a loop from
# the reception to the wards and back.
description: >-
  Waiting area -> west ward beds -> out; nurses reception <-> wards.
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
    wait_s: 20
  ward_4_beds:        # bedside, one position per bed
    positions: [[5.25, 39.4], [5.25, 41.2], [5.25, 43.0], [5.25, 44.8]]
    wait_s: 20
groups:
  - name: patients_w2
    count: 5
    speed: {mean: 1.0, std: 0.15}
    interval_s: 6
    spawn: [13.0, 2.2]
    journey:
      kind: path
      steps:
        - [13.0, 3.0]
        - {wait: waiting_area}
        - {wait: ward_2_beds}
        - {waypoint: [13.0, 0.7], distance_m: 0.4}
  - name: patients_w4
    count: 4
    speed: {mean: 1.0, std: 0.15}
    start_s: 3
    interval_s: 8
    spawn: [13.0, 2.2]
    journey:
      kind: path
      steps:
        - [13.0, 3.0]
        - {wait: waiting_area}
        - {wait: ward_4_beds}
        - {waypoint: [13.0, 0.7], distance_m: 0.4}
  - name: nurses
    count: 3
    speed: {mean: 1.3, std: 0.1}
    interval_s: 5
    spawn: [16.0, 4.5]
    journey:
      kind: loop
      steps:
        - [16.0, 4.5]
        - {wait: ward_2_beds}
        - {wait: ward_4_beds}
        - [12.6, 12.0]
