# h08 a busy lobby with nothing in the wards: a long line at reception, the waiting area
# full, people crossing between entrance and service corridors.
description: >-
  Lobby only: long reception line, waiting area, cross traffic between entrance and service
  corridors.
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
queues:
  reception:          # head at the desk, the line runs south
    positions: [reception, [18.0, 4.3], [18.0, 3.6], [18.0, 2.9], [18.0, 2.2], [18.0, 1.5]]
    service_time_s: 6
waiting_sets:
  waiting_area:       # in front of the three rows of chairs
    positions: [[3.25, 5.35], [4.45, 5.35], [5.65, 5.35], [6.85, 5.35], [3.25, 7.35],
                [4.45, 7.35], [5.65, 7.35], [6.85, 7.35], [3.25, 9.35], [4.45, 9.35],
                [5.65, 9.35], [6.85, 9.35]]
    wait_s: 40
groups:
  - name: patients
    count: 8
    speed: {mean: 1.0, std: 0.15}
    interval_s: 3
    spawn: [13.0, 2.2]
    journey:
      kind: loop
      steps:
        - [13.0, 3.0]
        - {queue: reception}
        - {wait: waiting_area}
        - [10.0, 11.5]
  - name: passers_west
    count: 3
    speed: {mean: 1.3, std: 0.1}
    interval_s: 6
    spawn: [13.0, 2.2]
    journey:
      kind: back_and_forth
      steps:
        - [13.0, 3.0]
        - [10.0, 11.0]
        - [1.2, 13.0]
  - name: passers_east
    count: 3
    speed: {mean: 1.3, std: 0.1}
    start_s: 2
    interval_s: 6
    spawn: [13.0, 2.2]
    journey:
      kind: back_and_forth
      steps:
        - [13.0, 3.0]
        - [22.0, 11.0]
        - [24.8, 13.0]
