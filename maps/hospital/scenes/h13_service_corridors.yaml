# h13 logistics: porters bring supplies from the lobby north through the WEST service
# corridor to the day room and return south through the CENTRAL corridor; cleaners go back
# and forth in the east service corridor.
description: >-
  Porters: west service corridor north, central corridor south; cleaners in the east service
  corridor.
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
groups:
  - name: porters
    count: 8
    speed: {mean: 1.25, std: 0.15}
    interval_s: 4
    spawn: [3.0, 12.0]
    journey:
      kind: loop
      steps:
        - [3.0, 12.0]
        - [1.2, 16.0]
        - [1.2, 45.0]
        - [6.0, 49.0]
        - [12.6, 46.5]
        - [12.6, 16.0]
        - [10.0, 12.0]
  - name: cleaners
    count: 4
    speed: {mean: 0.9, std: 0.1}
    interval_s: 9
    spawn: [24.8, 16.0]
    journey:
      kind: back_and_forth
      steps:
        - [24.8, 16.0]
        - [24.8, 30.0]
        - [24.8, 44.0]
