# Flow template of the hospital: its circulation structure, from which `egomod scenes generate`
# draws scene families (egomod/sim/families.py; schema in docs/simulation.md).
#
# Every scene switches 2-3 of the elements below on (a loop and a two-way corridor among them;
# odds in proportion to `frequency`), walks each loop and path in a random sense (balanced over a family), and splits
# a random number of people (6-30) among them. Metres, world frame (x east, y north); geometry in
# site.yaml:
#
#   lobby y 0 .. 14, central corridor x 11.5 .. 14.5 and service corridors x 0 .. 2.4 and
#   x 23.6 .. 26 (y 14.3 .. 46), day room y 46.3 .. 56; wards 1-4 west and 5-8 east of the
#   central corridor, doors on it (wards 1, 3, 6, 8 have two).
#
# Passages are segments across a corridor, a corridor's mouth or a door: every agent crosses
# each at its own lateral offset (drifting slowly), so streams are as wide as the corridor.
# "forward" is the order of `via`; e.g. the west circuit forward is north up the central
# corridor, west through the day room, south down the west service corridor, east through the
# lobby (counter-clockwise seen from above).
description: >-
  Hospital circulation: three circuits (west, east, outer), four through-ward rounds, two-way
  corridors, one-way staff paths and errands (admissions, ward visits, day-room visitors).
people: [6, 30]
warmup_s: 60
speed: [1.0, 1.35]
speed_std: 0.2
model:
  # Social force (JuPedSim's defaults): with inertia, counter-flows through 1.5 m ward doors
  # push past each other where the collision-free speed model locks (measured on 120 scenes of
  # this template: 0.4 % of walking time stalled vs 2.3 %), and paths wobble as real ones do.
  kind: social_force

passages:
  # lobby: the three corridor mouths (just south of them), and two north-south segments that
  # east-west traffic crosses north of the waiting chairs and of the reception desk
  lobby_mouth_w: [[0.0, 13.2], [2.4, 13.2]]
  lobby_mouth_c: [[11.5, 13.2], [14.5, 13.2]]
  lobby_mouth_e: [[23.6, 13.2], [26.0, 13.2]]
  lobby_west: [[7.0, 9.3], [7.0, 13.9]]
  lobby_east: [[19.0, 9.3], [19.0, 13.9]]
  lobby_centre: [[9.0, 7.5], [15.3, 7.5]]
  # the three corridors
  central_s: [[11.5, 15.0], [14.5, 15.0]]
  central_m: [[11.5, 30.0], [14.5, 30.0]]
  central_n: [[11.5, 45.3], [14.5, 45.3]]
  west_s: [[0.0, 15.0], [2.4, 15.0]]
  west_m: [[0.0, 30.0], [2.4, 30.0]]
  west_n: [[0.0, 45.3], [2.4, 45.3]]
  east_s: [[23.6, 15.0], [26.0, 15.0]]
  east_m: [[23.6, 30.0], [26.0, 30.0]]
  east_n: [[23.6, 45.3], [26.0, 45.3]]
  # day room: the three mouths (just north of them), and two segments south of the tables
  day_mouth_w: [[0.0, 47.0], [2.4, 47.0]]
  day_mouth_c: [[11.5, 47.0], [14.5, 47.0]]
  day_mouth_e: [[23.6, 47.0], [26.0, 47.0]]
  day_west: [[7.0, 46.4], [7.0, 49.5]]
  day_east: [[19.0, 46.4], [19.0, 49.5]]
  # two-door wards: both doors (along the door gap) and a north-south segment inside
  # (and segments across the central corridor level with each door)
  ward_1_door_s: [[11.35, 15.1], [11.35, 16.6]]
  ward_1_door_n: [[11.35, 19.7], [11.35, 21.2]]
  ward_1_corridor_s: [[11.5, 15.85], [14.5, 15.85]]
  ward_1_corridor_n: [[11.5, 20.45], [14.5, 20.45]]
  ward_1_in: [[6.0, 14.5], [6.0, 21.8]]
  ward_3_door_s: [[11.35, 31.1], [11.35, 32.6]]
  ward_3_door_n: [[11.35, 35.7], [11.35, 37.2]]
  ward_3_corridor_s: [[11.5, 31.85], [14.5, 31.85]]
  ward_3_corridor_n: [[11.5, 36.45], [14.5, 36.45]]
  ward_3_in: [[6.0, 30.5], [6.0, 37.8]]
  ward_6_door_s: [[14.65, 23.1], [14.65, 24.6]]
  ward_6_door_n: [[14.65, 27.7], [14.65, 29.2]]
  ward_6_corridor_s: [[11.5, 23.85], [14.5, 23.85]]
  ward_6_corridor_n: [[11.5, 28.45], [14.5, 28.45]]
  ward_6_in: [[20.0, 22.5], [20.0, 29.8]]
  ward_8_door_s: [[14.65, 39.1], [14.65, 40.6]]
  ward_8_door_n: [[14.65, 43.7], [14.65, 45.2]]
  ward_8_corridor_s: [[11.5, 39.85], [14.5, 39.85]]
  ward_8_corridor_n: [[11.5, 44.45], [14.5, 44.45]]
  ward_8_in: [[20.0, 38.5], [20.0, 45.8]]

queues:
  reception:          # head at the desk, the line runs south
    positions: [reception, [18.0, 4.3], [18.0, 3.6], [18.0, 2.9], [18.0, 2.2], [18.0, 1.5]]
    service_time_s: 6
waiting_sets:
  waiting_area:       # in front of the three rows of chairs
    positions: [[3.25, 5.35], [4.45, 5.35], [5.65, 5.35], [6.85, 5.35], [3.25, 7.35],
                [4.45, 7.35], [5.65, 7.35], [6.85, 7.35], [3.25, 9.35], [4.45, 9.35],
                [5.65, 9.35], [6.85, 9.35]]
    wait_s: 20
  ward_2_beds: {positions: [[5.25, 23.4], [5.25, 25.2], [5.25, 27.0], [5.25, 28.8]], wait_s: 15}
  ward_4_beds: {positions: [[5.25, 39.4], [5.25, 41.2], [5.25, 43.0], [5.25, 44.8]], wait_s: 15}
  ward_5_beds: {positions: [[20.75, 15.4], [20.75, 17.2], [20.75, 19.0], [20.75, 20.8]],
                wait_s: 15}
  ward_7_beds: {positions: [[20.75, 31.4], [20.75, 33.2], [20.75, 35.0], [20.75, 36.8]],
                wait_s: 15}
  lobby_meeting:      # a party stops to talk in the south of the lobby
    around: [9.2, 3.4]
    count: 3
    radius_m: 0.5
    wait_s: 25
  day_tables:         # around the day room's four tables
    positions: [[5.0, 49.5], [5.0, 51.5], [4.0, 50.5], [6.0, 50.5], [8.0, 52.0], [8.0, 54.0],
                [7.0, 53.0], [9.0, 53.0], [19.0, 52.0], [19.0, 54.0], [18.0, 53.0],
                [20.0, 53.0], [22.0, 49.5], [22.0, 51.5], [21.0, 50.5], [23.0, 50.5]]
    wait_s: 20

chat_spots:           # where 2-3 people may stand and talk, clear of the main streams (a
                      # group standing in a stream traps social-force walkers behind it)
  lobby_southwest: {at: [2.6, 2.2], radius_m: 0.45}
  reception_side: {at: [22.0, 8.0], radius_m: 0.45}
  day_room: {at: [13.0, 52.5], radius_m: 0.45}
standing_probability: 0.25

elements_per_scene: [2, 3]
elements:
  # ---- loops: a sense per scene (every scene has at least one); a head count walks them
  # round, 15-40 % of it the other way (counter_share, the default)
  west_circuit:
    kind: loop
    frequency: 3
    people: [3, 16]
    via: [lobby_mouth_c, central_s, central_m, central_n, day_mouth_c, day_west, day_mouth_w,
          west_n, west_m, west_s, lobby_mouth_w, lobby_west]
  east_circuit:
    kind: loop
    frequency: 3
    people: [3, 16]
    via: [lobby_mouth_c, central_s, central_m, central_n, day_mouth_c, day_east, day_mouth_e,
          east_n, east_m, east_s, lobby_mouth_e, lobby_east]
  outer_circuit:
    kind: loop
    frequency: 2
    people: [3, 16]
    via: [lobby_mouth_w, west_s, west_m, west_n, day_mouth_w, day_west, day_east, day_mouth_e,
          east_n, east_m, east_s, lobby_mouth_e, lobby_east, lobby_west]
  ward_1_round:       # forward: in through the south door, out through the north door
    kind: loop
    frequency: 0.5
    people: [2, 6]
    via: [ward_1_corridor_n, ward_1_door_n, ward_1_in, ward_1_door_s, ward_1_corridor_s]
  ward_3_round:
    kind: loop
    frequency: 0.5
    people: [2, 6]
    via: [ward_3_corridor_n, ward_3_door_n, ward_3_in, ward_3_door_s, ward_3_corridor_s]
  ward_6_round:
    kind: loop
    frequency: 0.5
    people: [2, 6]
    via: [ward_6_corridor_n, ward_6_door_n, ward_6_in, ward_6_door_s, ward_6_corridor_s]
  ward_8_round:
    kind: loop
    frequency: 0.5
    people: [2, 6]
    via: [ward_8_corridor_n, ward_8_door_n, ward_8_in, ward_8_door_s, ward_8_corridor_s]
  # ---- two-way corridors: people walk back and forth, both directions at once
  central_two_way:
    kind: corridor
    frequency: 2
    people: [3, 14]
    via: [lobby_mouth_c, central_s, central_m, central_n, day_mouth_c]
  west_two_way:
    kind: corridor
    people: [3, 10]
    via: [lobby_mouth_w, west_s, west_m, west_n, day_mouth_w]
  east_two_way:
    kind: corridor
    people: [3, 10]
    via: [lobby_mouth_e, east_s, east_m, east_n, day_mouth_e]
  lobby_two_way:
    kind: corridor
    people: [3, 8]
    via: [lobby_mouth_w, lobby_west, lobby_east, lobby_mouth_e]
  day_room_two_way:
    kind: corridor
    people: [3, 8]
    via: [day_mouth_w, day_west, day_east, day_mouth_e]
  # ---- one-way paths: a direction per scene; Poisson arrivals leave at the end
  staff_central:
    kind: path
    people: [2, 10]
    via: [[13.0, 2.5], lobby_centre, lobby_mouth_c, central_s, central_m, central_n, day_mouth_c,
          [13.0, 51.0]]
  staff_west:
    kind: path
    frequency: 0.7
    people: [2, 8]
    via: [[13.0, 2.5], lobby_centre, lobby_west, lobby_mouth_w, west_s, west_m, west_n,
          day_mouth_w, [1.2, 50.5]]
  staff_east:
    kind: path
    frequency: 0.7
    people: [2, 8]
    via: [[13.0, 2.5], lobby_centre, lobby_east, lobby_mouth_e, east_s, east_m, east_n,
          day_mouth_e, [24.8, 50.5]]
  # ---- errands: origin -> stops -> destination, Poisson arrivals, in this order
  admissions:
    kind: errand
    people: [2, 10]
    party_size: [1, 2]
    via: [[13.0, 2.5], {queue: reception}, {wait: waiting_area}, [13.0, 0.8]]
  visit_ward_2:
    kind: errand
    frequency: 0.4
    people: [2, 5]
    party_size: [1, 2]
    via: [[13.0, 2.5], lobby_centre, lobby_mouth_c, central_s, {wait: ward_2_beds}, central_s,
          lobby_mouth_c, lobby_centre, [13.0, 0.8]]
  visit_ward_4:
    kind: errand
    frequency: 0.4
    people: [2, 5]
    party_size: [1, 2]
    via: [[13.0, 2.5], lobby_centre, lobby_mouth_c, central_s, central_m, {wait: ward_4_beds},
          central_m, central_s, lobby_mouth_c, lobby_centre, [13.0, 0.8]]
  visit_ward_5:
    kind: errand
    frequency: 0.4
    people: [2, 5]
    party_size: [1, 2]
    via: [[13.0, 2.5], lobby_centre, lobby_mouth_c, central_s, {wait: ward_5_beds}, central_s,
          lobby_mouth_c, lobby_centre, [13.0, 0.8]]
  visit_ward_7:
    kind: errand
    frequency: 0.4
    people: [2, 5]
    party_size: [1, 2]
    via: [[13.0, 2.5], lobby_centre, lobby_mouth_c, central_s, central_m, {wait: ward_7_beds},
          central_m, central_s, lobby_mouth_c, lobby_centre, [13.0, 0.8]]
  day_room_visitors:
    kind: errand
    people: [2, 10]
    party_size: [1, 3]
    via: [[13.0, 2.5], lobby_centre, lobby_mouth_c, central_s, central_m, central_n,
          day_mouth_c, {wait: day_tables}, day_mouth_c, central_n, central_m, central_s,
          lobby_mouth_c, lobby_centre, [13.0, 0.8]]
  lobby_meeting:      # parties of 2-3 come in, stop to talk, and leave
    kind: errand
    frequency: 0.5
    people: [2, 6]
    party_size: [2, 3]
    via: [[13.0, 2.5], {wait: lobby_meeting}, [13.0, 0.8]]
