# h14 peak hour, everything at once and changing over time: arrivals queue and wait, are sent
# to beds in wards 5 and 7, visitors go to the day room, doctors round ward_2 and ward_6;
# groups start at very different times, so the flow keeps changing.
description: >-
  Peak hour mix: reception queue, waiting area, beds in wards 2, 5, 6, 7, day room visitors,
  doctors' rounds.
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
queues:
  reception:          # head at the desk, the line runs south
    positions: [reception, [18.0, 4.3], [18.0, 3.6], [18.0, 2.9], [18.0, 2.2], [18.0, 1.5]]
    service_time_s: 7
waiting_sets:
  waiting_area:       # in front of the three rows of chairs
    positions: [[3.25, 5.35], [4.45, 5.35], [5.65, 5.35], [6.85, 5.35], [3.25, 7.35],
                [4.45, 7.35], [5.65, 7.35], [6.85, 7.35], [3.25, 9.35], [4.45, 9.35],
                [5.65, 9.35], [6.85, 9.35]]
    wait_s: 20
  ward_2_beds:        # bedside, one position per bed
    positions: [[5.25, 23.4], [5.25, 25.2], [5.25, 27.0], [5.25, 28.8]]
    wait_s: 12
  ward_5_beds:        # bedside, one position per bed
    positions: [[20.75, 15.4], [20.75, 17.2], [20.75, 19.0], [20.75, 20.8]]
    wait_s: 12
  ward_6_beds:        # bedside, one position per bed
    positions: [[20.75, 23.4], [20.75, 25.2], [20.75, 27.0], [20.75, 28.8]]
    wait_s: 12
  ward_7_beds:        # bedside, one position per bed
    positions: [[20.75, 31.4], [20.75, 33.2], [20.75, 35.0], [20.75, 36.8]]
    wait_s: 12
  day_tables:         # around the day room's four tables
    positions: [[5.0, 49.5], [5.0, 51.5], [4.0, 50.5], [6.0, 50.5], [8.0, 52.0], [8.0, 54.0],
                [7.0, 53.0], [9.0, 53.0], [19.0, 52.0], [19.0, 54.0], [18.0, 53.0],
                [20.0, 53.0], [22.0, 49.5], [22.0, 51.5], [21.0, 50.5], [23.0, 50.5]]
    wait_s: 25
groups:
  - name: arrivals
    count: 5
    speed: {mean: 1.05, std: 0.2}
    interval_s: 5
    spawn: [13.0, 2.2]
    journey:
      kind: path
      steps:
        - [13.0, 3.0]
        - {queue: reception}
        - {wait: waiting_area}
        - {wait: ward_5_beds}
        - {wait: ward_7_beds}
        - {waypoint: [13.0, 0.7], distance_m: 0.4}
  - name: visitors
    count: 4
    speed: {mean: 1.2, std: 0.2}
    start_s: 20
    interval_s: 9
    spawn: [13.0, 2.2]
    journey:
      kind: path
      steps:
        - [13.0, 3.0]
        - [24.8, 14.0]
        - [24.8, 44.0]
        - {wait: day_tables}
        - [13.0, 30.0]
        - {waypoint: [13.0, 0.7], distance_m: 0.4}
  - name: doctors
    count: 4
    speed: {mean: 1.3, std: 0.1}
    start_s: 40
    interval_s: 6
    spawn: [13.0, 20.0]
    journey:
      kind: back_and_forth
      steps:
        - {wait: ward_2_beds}
        - [13.0, 24.0]
        - {wait: ward_6_beds}
  - name: runner
    count: 2
    speed: {mean: 1.5, std: 0.1}
    start_s: 60
    interval_s: 30
    spawn: [13.0, 12.0]
    journey:
      kind: loop
      steps:
        - [13.0, 12.0]
        - [13.0, 47.0]
        - [1.2, 46.0]
        - [1.2, 13.0]
