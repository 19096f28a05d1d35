# h12 night shift: few, slow staff with long stays at the beds of all wards, one round each
# side; the lobby is nearly empty.
description: >-
  Night shift: slow rounds with long bedside stays, west and east teams; a night porter.
dt_s: 0.01
warmup_s: 150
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
    wait_s: 35
  ward_2_beds:        # bedside, one position per bed
    positions: [[5.25, 23.4], [5.25, 25.2], [5.25, 27.0], [5.25, 28.8]]
    wait_s: 35
  ward_3_beds:        # bedside, one position per bed
    positions: [[5.25, 31.4], [5.25, 33.2], [5.25, 35.0], [5.25, 36.8]]
    wait_s: 35
  ward_4_beds:        # bedside, one position per bed
    positions: [[5.25, 39.4], [5.25, 41.2], [5.25, 43.0], [5.25, 44.8]]
    wait_s: 35
  ward_5_beds:        # bedside, one position per bed
    positions: [[20.75, 15.4], [20.75, 17.2], [20.75, 19.0], [20.75, 20.8]]
    wait_s: 35
  ward_6_beds:        # bedside, one position per bed
    positions: [[20.75, 23.4], [20.75, 25.2], [20.75, 27.0], [20.75, 28.8]]
    wait_s: 35
  ward_7_beds:        # bedside, one position per bed
    positions: [[20.75, 31.4], [20.75, 33.2], [20.75, 35.0], [20.75, 36.8]]
    wait_s: 35
  ward_8_beds:        # bedside, one position per bed
    positions: [[20.75, 39.4], [20.75, 41.2], [20.75, 43.0], [20.75, 44.8]]
    wait_s: 35
groups:
  - name: west_round
    count: 4
    speed: {mean: 0.95, std: 0.1}
    interval_s: 12
    spawn: [12.4, 14.8]
    journey:
      kind: loop
      steps:
        - [12.4, 14.8]
        - {wait: ward_1_beds}
        - {wait: ward_2_beds}
        - {wait: ward_3_beds}
        - {wait: ward_4_beds}
        - [12.4, 45.5]
  - name: east_round
    count: 4
    speed: {mean: 0.95, std: 0.1}
    start_s: 6
    interval_s: 12
    spawn: [13.6, 45.5]
    journey:
      kind: loop
      steps:
        - [13.6, 45.5]
        - {wait: ward_8_beds}
        - {wait: ward_7_beds}
        - {wait: ward_6_beds}
        - {wait: ward_5_beds}
        - [13.6, 14.8]
  - name: porter
    count: 2
    speed: {mean: 1.1, std: 0.1}
    interval_s: 20
    spawn: [13.0, 8.0]
    journey:
      kind: back_and_forth
      steps:
        - [13.0, 8.0]
        - [13.0, 30.0]
        - [13.0, 50.0]
