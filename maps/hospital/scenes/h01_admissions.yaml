# h01 admissions: the lobby at work. Patients enter, queue at reception, sit in the waiting
# area and leave through the entrance again; nurses shuttle between the lobby and the first
# two wards (ward_1 west, ward_5 east) along the central corridor.
description: >-
  Patients: entrance -> reception queue -> waiting area -> out; nurses: lobby <-> wards 1 and
  5.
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
    service_time_s: 5
waiting_sets:
  waiting_area:       # in front of the three rows of chairs
    positions: [[3.25, 5.35], [4.45, 5.35], [5.65, 5.35], [6.85, 5.35], [3.25, 7.35],
                [4.45, 7.35], [5.65, 7.35], [6.85, 7.35], [3.25, 9.35], [4.45, 9.35],
                [5.65, 9.35], [6.85, 9.35]]
    wait_s: 25
  ward_1_beds:        # bedside, one position per bed
    positions: [[5.25, 15.4], [5.25, 17.2], [5.25, 19.0], [5.25, 20.8]]
    wait_s: 15
  ward_5_beds:        # bedside, one position per bed
    positions: [[20.75, 15.4], [20.75, 17.2], [20.75, 19.0], [20.75, 20.8]]
    wait_s: 15
groups:
  - name: patients
    # One-way: a patient who left is replaced by a new arrival at the entrance.
    count: 8
    speed: {mean: 1.05, std: 0.15}
    interval_s: 7
    spawn: [13.0, 2.2]
    journey:
      kind: path
      steps:
        - [13.0, 3.0]
        - {queue: reception}
        - {wait: waiting_area}
        - {waypoint: [13.0, 0.7], distance_m: 0.4}
  - name: nurses
    count: 4
    speed: {mean: 1.3, std: 0.1}
    start_s: 2
    interval_s: 5
    journey:
      kind: loop
      steps:
        - [13.0, 11.0]
        - {wait: ward_5_beds}
        - {wait: ward_1_beds}
        - [12.4, 12.5]
