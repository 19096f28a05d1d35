# Flow template of the office: its circulation structure, from which `egomod scenes generate`
# draws scene families (egomod/sim/families.py; schema in docs/simulation.md).
#
# The room (y 3 .. 9) and the corridor (y 0 .. 2.7) are joined by door_west (x 1.2 .. 2.4) and
# door_east (x 11.6 .. 12.8); see site.yaml. The element that decides flowplan's A -> B demo is
# the door loop: walked "forward" (east along the corridor, north through the east door, west
# across the room, south through the west door; counter-clockwise seen from above, as in the
# hand-made office_base scene) room -> corridor traffic uses the west door, so A -> B goes with
# the flow on its short route; walked in reverse, the west door carries corridor -> room
# traffic and A -> B with the flow is the long way round. Every scene has a loop; the door loop
# is the most frequent one.
description: >-
  Office circulation: the door loop through both doors, loops inside the corridor and round
  the room, two-way traffic along the corridor and across the room, the L-shaped path of the
  paper's office and desk errands through either door.
people: [3, 12]
warmup_s: 30
speed: [1.0, 1.35]
speed_std: 0.2
model:
  # As for the hospital: social force, which lets counter-flows through the 1.2 m doors pass.
  kind: social_force

passages:
  door_w: [[1.2, 2.85], [2.4, 2.85]]
  door_e: [[11.6, 2.85], [12.8, 2.85]]
  # across the corridor (north-south segments)
  corridor_w: [[3.0, 0.0], [3.0, 2.7]]
  corridor_mid: [[7.0, 0.0], [7.0, 2.7]]
  corridor_e: [[11.0, 0.0], [11.0, 2.7]]
  corridor_end_w: [[0.7, 0.0], [0.7, 2.7]]
  corridor_end_e: [[13.3, 0.0], [13.3, 2.7]]
  # the corridor's halves (for a loop inside it: out along one side, back along the other)
  corridor_w_north: [[3.0, 1.35], [3.0, 2.7]]
  corridor_e_north: [[11.0, 1.35], [11.0, 2.7]]
  corridor_e_south: [[11.0, 0.0], [11.0, 1.35]]
  corridor_w_south: [[3.0, 0.0], [3.0, 1.35]]
  # across the room (north-south segments; the meeting table is at x 9 .. 11, y 5.6 .. 6.6)
  room_w: [[3.0, 3.0], [3.0, 8.2]]
  room_mid: [[7.0, 3.0], [7.0, 7.6]]
  room_e: [[11.5, 3.0], [11.5, 7.6]]
  room_sw: [[3.0, 3.0], [3.0, 5.0]]
  room_se: [[12.5, 3.0], [12.5, 5.0]]
  room_ne: [[12.5, 6.0], [12.5, 8.1]]
  room_nw: [[3.0, 6.0], [3.0, 8.1]]

waiting_sets:
  desks:              # in front of the four desks and at the meeting table
    positions: [[2.3, 7.7], [5.3, 7.7], [8.7, 7.7], [11.7, 7.7], [10.0, 5.1], [10.0, 7.1]]
    wait_s: 12

chat_spots:           # where 2-3 people may stand and talk, in the room's quiet corner
  room_corner: {at: [0.9, 7.8], radius_m: 0.45}
standing_probability: 0.2

elements_per_scene: [1, 2]
elements:
  # ---- loops: a sense per scene (every scene has at least one)
  door_loop:
    kind: loop
    frequency: 4
    people: [2, 10]
    via: [corridor_w, corridor_mid, corridor_e, door_e, room_e, room_mid, room_w, door_w]
  corridor_loop:      # forward: east along the corridor's north half, west along the south
    kind: loop
    people: [2, 6]
    via: [corridor_w_north, corridor_e_north, corridor_e_south, corridor_w_south]
  room_loop:          # forward: east along the room's south side, west along the north
    kind: loop
    people: [2, 8]
    via: [room_sw, room_se, room_ne, room_nw]
  # ---- two-way traffic
  corridor_two_way:
    kind: corridor
    people: [2, 6]
    via: [corridor_end_w, corridor_mid, corridor_end_e]
  room_two_way:
    kind: corridor
    people: [2, 6]
    via: [room_w, room_mid, room_e]
  # ---- one-way: the paper's L-shaped path (forward: room -> west door -> corridor east)
  l_path:
    kind: path
    frequency: 0.7
    people: [1, 4]
    via: [[2.3, 7.6], door_w, corridor_w, corridor_mid, corridor_e, [13.4, 1.35]]
  # ---- errands: to a desk and back through the same door
  desk_visit_east:
    kind: errand
    frequency: 0.5
    people: [1, 4]
    via: [[13.4, 1.35], corridor_e, door_e, {wait: desks}, door_e, corridor_e, [13.4, 1.35]]
  desk_visit_west:
    kind: errand
    frequency: 0.5
    people: [1, 4]
    via: [[0.6, 1.35], door_w, {wait: desks}, door_w, [0.6, 1.35]]
