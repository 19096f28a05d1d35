# Office replica of the EgoMoD paper's real-world experiment (§V-G): a main room and an
# adjacent corridor along its south side, joined by two doors. Metres, world frame (x right,
# y up). The building's inside is 14 m × 9 m; the outline's boundary is wall group "outer".
#
#   y = 9.0  +--------------------------------------------------+
#            |  desk_1   desk_2        desk_3   desk_4          |
#            |                                                  |   room  y 3.0 .. 9.0
#            |          A               meeting_table           |
#            |                                                  |
#   y = 3.0  +----+ door_west +-----------------+ door_east +---+   partition y 2.7 .. 3.0
#   y = 2.7  |         B                                        |   corridor y 0 .. 2.7
#   y = 0.0  +--------------------------------------------------+
#            x = 0       1.2-2.4                11.6-12.8       x = 14
#
# Doors are the gaps between wall polylines (flat wall ends): door_west x 1.2 .. 2.4,
# door_east x 11.6 .. 12.8, both 1.2 m wide.
name: office
description: >-
  Real-world office replica: main room (14 x 6 m) and corridor (14 x 2.7 m) joined by two
  1.2 m doors near the two ends of the 0.3 m partition wall.
outline: [[0.0, 0.0], [14.0, 0.0], [14.0, 9.0], [0.0, 9.0]]
wall_thickness: 0.3
walls:
  # The partition between corridor (south) and room (north), centre line y = 2.85.
  - {group: partition, points: [[0.0, 2.85], [1.2, 2.85]]}
  - {group: partition, points: [[2.4, 2.85], [11.6, 2.85]]}
  - {group: partition, points: [[12.8, 2.85], [14.0, 2.85]]}
furniture:
  # Desks against the north wall; the open floor y 3 .. 8.2 stays free for the agents'
  # L-shaped path and the loop through both doors.
  - {name: desk_1, kind: desk, box: [1.5, 8.2, 3.1, 9.0]}
  - {name: desk_2, kind: desk, box: [4.5, 8.2, 6.1, 9.0]}
  - {name: desk_3, kind: desk, box: [7.9, 8.2, 9.5, 9.0]}
  - {name: desk_4, kind: desk, box: [10.9, 8.2, 12.5, 9.0]}
  - {name: meeting_table, kind: table, box: [9.0, 5.6, 11.0, 6.6]}
  - {name: cabinet, kind: cabinet, box: [0.0, 5.0, 0.5, 7.0]}
