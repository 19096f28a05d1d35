# Hospital floor inspired by the EgoMoD paper's simulation (AWS RoboMaker Hospital World,
# about 26 m x 56 m, §V-A). Metres, world frame (x right = east, y up = north).
#
#   y 46.3 .. 56    day room (tables, sofas), reached by all three corridors
#   y 14.3 .. 46.0  wards: ward_1..4 west (x 2.7 .. 11.2), ward_5..8 east (x 14.8 .. 23.3),
#                   each 8.5 m x 7.7 m with 4 beds and one or two 1.5 m doors on the
#                   central corridor (x 11.5 .. 14.5); service corridors along the west
#                   (x 0 .. 2.4) and east (x 23.6 .. 26) facades give alternative routes
#   y 0 .. 14.0     lobby: entrance (south wall, x ~ 13), reception desk (east), waiting
#                   area with three rows of chairs (west)
#
# Walls are 0.3 m thick (= the raster resolution; axis-aligned, so the 0.30 m raster
# cannot leak through them). Doors are the gaps between wall polylines.
name: hospital
description: >-
  Hospital floor: lobby with entrance, reception and waiting area; central corridor with
  eight wards (beds) on both sides; two service corridors; day room at the north end.
outline: [[0.0, 0.0], [26.0, 0.0], [26.0, 56.0], [0.0, 56.0]]
wall_thickness: 0.3
walls:
  # Lobby / wards (y 14.0 .. 14.3) and wards / day room (y 46.0 .. 46.3); the gaps are
  # the three corridors' mouths.
  - {group: lobby, points: [[2.4, 14.15], [11.5, 14.15]]}
  - {group: lobby, points: [[14.5, 14.15], [23.6, 14.15]]}
  - {group: day_room, points: [[2.4, 46.15], [11.5, 46.15]]}
  - {group: day_room, points: [[14.5, 46.15], [23.6, 46.15]]}
  # Service corridor walls (no doors), y 14.0 .. 46.3.
  - {group: service, points: [[2.55, 14.0], [2.55, 46.3]]}
  - {group: service, points: [[23.45, 14.0], [23.45, 46.3]]}
  # Ward partitions (T-joints onto the centre lines of the corridor walls).
  - {group: ward, points: [[2.55, 22.15], [11.35, 22.15]]}
  - {group: ward, points: [[14.65, 22.15], [23.45, 22.15]]}
  - {group: ward, points: [[2.55, 30.15], [11.35, 30.15]]}
  - {group: ward, points: [[14.65, 30.15], [23.45, 30.15]]}
  - {group: ward, points: [[2.55, 38.15], [11.35, 38.15]]}
  - {group: ward, points: [[14.65, 38.15], [23.45, 38.15]]}
  # Central corridor walls, cut by the ward doors (1.5 m gaps).
  - {group: corridor, points: [[11.35, 14.0], [11.35, 15.1]]}
  - {group: corridor, points: [[11.35, 16.6], [11.35, 19.7]]}
  - {group: corridor, points: [[11.35, 21.2], [11.35, 25.4]]}
  - {group: corridor, points: [[11.35, 26.9], [11.35, 31.1]]}
  - {group: corridor, points: [[11.35, 32.6], [11.35, 35.7]]}
  - {group: corridor, points: [[11.35, 37.2], [11.35, 41.4]]}
  - {group: corridor, points: [[11.35, 42.9], [11.35, 46.3]]}
  - {group: corridor, points: [[14.65, 14.0], [14.65, 17.4]]}
  - {group: corridor, points: [[14.65, 18.9], [14.65, 23.1]]}
  - {group: corridor, points: [[14.65, 24.6], [14.65, 27.7]]}
  - {group: corridor, points: [[14.65, 29.2], [14.65, 33.4]]}
  - {group: corridor, points: [[14.65, 34.9], [14.65, 39.1]]}
  - {group: corridor, points: [[14.65, 40.6], [14.65, 43.7]]}
  - {group: corridor, points: [[14.65, 45.2], [14.65, 46.3]]}
furniture:
  # Lobby: L-shaped reception desk (staff inside the L), waiting chairs 0.5 m, 3 rows x 9.
  - name: reception_desk
    kind: reception_desk
    polygon: [[15.5, 6.0], [20.5, 6.0], [20.5, 9.0], [19.7, 9.0], [19.7, 6.8], [15.5, 6.8]]
  - {name: chair_1_1, kind: chair, box: [3.0, 4.5, 3.5, 5.0]}
  - {name: chair_1_2, kind: chair, box: [3.6, 4.5, 4.1, 5.0]}
  - {name: chair_1_3, kind: chair, box: [4.2, 4.5, 4.7, 5.0]}
  - {name: chair_1_4, kind: chair, box: [4.8, 4.5, 5.3, 5.0]}
  - {name: chair_1_5, kind: chair, box: [5.4, 4.5, 5.9, 5.0]}
  - {name: chair_1_6, kind: chair, box: [6.0, 4.5, 6.5, 5.0]}
  - {name: chair_1_7, kind: chair, box: [6.6, 4.5, 7.1, 5.0]}
  - {name: chair_1_8, kind: chair, box: [7.2, 4.5, 7.7, 5.0]}
  - {name: chair_1_9, kind: chair, box: [7.8, 4.5, 8.3, 5.0]}
  - {name: chair_2_1, kind: chair, box: [3.0, 6.5, 3.5, 7.0]}
  - {name: chair_2_2, kind: chair, box: [3.6, 6.5, 4.1, 7.0]}
  - {name: chair_2_3, kind: chair, box: [4.2, 6.5, 4.7, 7.0]}
  - {name: chair_2_4, kind: chair, box: [4.8, 6.5, 5.3, 7.0]}
  - {name: chair_2_5, kind: chair, box: [5.4, 6.5, 5.9, 7.0]}
  - {name: chair_2_6, kind: chair, box: [6.0, 6.5, 6.5, 7.0]}
  - {name: chair_2_7, kind: chair, box: [6.6, 6.5, 7.1, 7.0]}
  - {name: chair_2_8, kind: chair, box: [7.2, 6.5, 7.7, 7.0]}
  - {name: chair_2_9, kind: chair, box: [7.8, 6.5, 8.3, 7.0]}
  - {name: chair_3_1, kind: chair, box: [3.0, 8.5, 3.5, 9.0]}
  - {name: chair_3_2, kind: chair, box: [3.6, 8.5, 4.1, 9.0]}
  - {name: chair_3_3, kind: chair, box: [4.2, 8.5, 4.7, 9.0]}
  - {name: chair_3_4, kind: chair, box: [4.8, 8.5, 5.3, 9.0]}
  - {name: chair_3_5, kind: chair, box: [5.4, 8.5, 5.9, 9.0]}
  - {name: chair_3_6, kind: chair, box: [6.0, 8.5, 6.5, 9.0]}
  - {name: chair_3_7, kind: chair, box: [6.6, 8.5, 7.1, 9.0]}
  - {name: chair_3_8, kind: chair, box: [7.2, 8.5, 7.7, 9.0]}
  - {name: chair_3_9, kind: chair, box: [7.8, 8.5, 8.3, 9.0]}
  # Beds (2.1 m x 1.0 m), heads against the service-corridor walls.
  - {name: ward_1_bed_1, kind: bed, box: [2.7, 14.9, 4.8, 15.9]}
  - {name: ward_1_bed_2, kind: bed, box: [2.7, 16.7, 4.8, 17.7]}
  - {name: ward_1_bed_3, kind: bed, box: [2.7, 18.5, 4.8, 19.5]}
  - {name: ward_1_bed_4, kind: bed, box: [2.7, 20.3, 4.8, 21.3]}
  - {name: ward_2_bed_1, kind: bed, box: [2.7, 22.9, 4.8, 23.9]}
  - {name: ward_2_bed_2, kind: bed, box: [2.7, 24.7, 4.8, 25.7]}
  - {name: ward_2_bed_3, kind: bed, box: [2.7, 26.5, 4.8, 27.5]}
  - {name: ward_2_bed_4, kind: bed, box: [2.7, 28.3, 4.8, 29.3]}
  - {name: ward_3_bed_1, kind: bed, box: [2.7, 30.9, 4.8, 31.9]}
  - {name: ward_3_bed_2, kind: bed, box: [2.7, 32.7, 4.8, 33.7]}
  - {name: ward_3_bed_3, kind: bed, box: [2.7, 34.5, 4.8, 35.5]}
  - {name: ward_3_bed_4, kind: bed, box: [2.7, 36.3, 4.8, 37.3]}
  - {name: ward_4_bed_1, kind: bed, box: [2.7, 38.9, 4.8, 39.9]}
  - {name: ward_4_bed_2, kind: bed, box: [2.7, 40.7, 4.8, 41.7]}
  - {name: ward_4_bed_3, kind: bed, box: [2.7, 42.5, 4.8, 43.5]}
  - {name: ward_4_bed_4, kind: bed, box: [2.7, 44.3, 4.8, 45.3]}
  - {name: ward_5_bed_1, kind: bed, box: [21.2, 14.9, 23.3, 15.9]}
  - {name: ward_5_bed_2, kind: bed, box: [21.2, 16.7, 23.3, 17.7]}
  - {name: ward_5_bed_3, kind: bed, box: [21.2, 18.5, 23.3, 19.5]}
  - {name: ward_5_bed_4, kind: bed, box: [21.2, 20.3, 23.3, 21.3]}
  - {name: ward_6_bed_1, kind: bed, box: [21.2, 22.9, 23.3, 23.9]}
  - {name: ward_6_bed_2, kind: bed, box: [21.2, 24.7, 23.3, 25.7]}
  - {name: ward_6_bed_3, kind: bed, box: [21.2, 26.5, 23.3, 27.5]}
  - {name: ward_6_bed_4, kind: bed, box: [21.2, 28.3, 23.3, 29.3]}
  - {name: ward_7_bed_1, kind: bed, box: [21.2, 30.9, 23.3, 31.9]}
  - {name: ward_7_bed_2, kind: bed, box: [21.2, 32.7, 23.3, 33.7]}
  - {name: ward_7_bed_3, kind: bed, box: [21.2, 34.5, 23.3, 35.5]}
  - {name: ward_7_bed_4, kind: bed, box: [21.2, 36.3, 23.3, 37.3]}
  - {name: ward_8_bed_1, kind: bed, box: [21.2, 38.9, 23.3, 39.9]}
  - {name: ward_8_bed_2, kind: bed, box: [21.2, 40.7, 23.3, 41.7]}
  - {name: ward_8_bed_3, kind: bed, box: [21.2, 42.5, 23.3, 43.5]}
  - {name: ward_8_bed_4, kind: bed, box: [21.2, 44.3, 23.3, 45.3]}
  # Day room: four tables and two sofas against the north wall.
  - {name: table_1, kind: table, box: [4.4, 49.9, 5.6, 51.1]}
  - {name: table_2, kind: table, box: [7.4, 52.4, 8.6, 53.6]}
  - {name: table_3, kind: table, box: [18.4, 52.4, 19.6, 53.6]}
  - {name: table_4, kind: table, box: [21.4, 49.9, 22.6, 51.1]}
  - {name: sofa_1, kind: sofa, box: [8.5, 55.1, 11.0, 56.0]}
  - {name: sofa_2, kind: sofa, box: [15.0, 55.1, 17.5, 56.0]}
