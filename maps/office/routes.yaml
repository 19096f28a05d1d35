# Robot routes of the office [m, world frame]; see egomod/sim/routes.py for the format.
# The robot drives them at constant speed (default 0.8 m/s) while recording egocentric clips.
# Together they see the whole room and corridor and pass both doors in both directions:
#
#   room_corridor_loop   up through door_west, east along the room, down through door_east,
#                        back west along the corridor (a loop through both doors)
#   room_perimeter       anticlockwise round the room, between the desks and the partition
#   corridor             the corridor end to end (there and back when looped)
#   A_to_B_west          the A -> B errand through the west door (the short way)
#
# Waypoints keep >= 0.5 m from walls and furniture and cross the doors (1.2 m) at their
# centre lines x = 1.8 and x = 12.2.
routes:
  - name: room_corridor_loop
    description: "loop through both doors: corridor west end, room south side, corridor"
    closed: true
    waypoints: [[1.8, 1.35], [1.8, 4.2], [12.2, 4.2], [12.2, 1.35]]
  - name: room_perimeter
    description: "anticlockwise round the main room, past the desks and the meeting table"
    closed: true
    waypoints: [[1.3, 3.8], [13.2, 3.8], [13.2, 7.6], [1.3, 7.6]]
  - name: corridor
    description: "the corridor from its west to its east end"
    waypoints: [[0.6, 1.35], [13.4, 1.35]]
  - name: A_to_B_west
    description: "from A in the room through door_west to B in the corridor"
    waypoints: [A, [1.8, 4.5], [1.8, 1.35], B]
