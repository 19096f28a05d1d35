# Robot routes of the hospital [m, world frame]; see egomod/sim/routes.py for the format.
# The robot drives them at constant speed (default 0.8 m/s) while recording egocentric clips.
# Together they see the lobby (entrance, reception, waiting area), the central corridor, all
# eight wards, both service corridors and the day room:
#
#   central_corridor   entrance -> day room straight up the central corridor
#   lobby_loop         round the lobby, past the entrance and the reception desk
#   waiting_area       between the three rows of waiting chairs (a zig-zag loop)
#   west_wards         corridor, into wards 1-4 through their doors and out again
#   east_wards         the same for wards 5-8
#   west_service       lobby -> west service corridor -> day room -> central corridor
#   east_service       lobby -> east service corridor -> day room -> central corridor
#   day_room_loop      round the day room, between the tables and the sofas
#
# Waypoints keep >= 0.4 m from walls and furniture; ward doors (1.5 m) are crossed on their
# centre lines (the y of each ward_*_door place).
routes:
  - name: central_corridor
    description: "from the entrance up the central corridor to the day room"
    waypoints: [entrance, [13.0, 12.0], central_corridor, [13.0, 48.5]]
  - name: lobby_loop
    description: "anticlockwise round the lobby: entrance, reception, the lobby's north side"
    closed: true
    waypoints: [[10.5, 1.5], [24.5, 1.5], [24.5, 12.5], [10.5, 12.5]]
  - name: waiting_area
    description: "zig-zag between the rows of waiting chairs, back up the west side"
    closed: true
    waypoints: [[1.5, 3.0], [9.5, 3.0], [9.5, 5.75], [1.5, 5.75], [1.5, 7.75], [9.5, 7.75],
                [9.5, 10.5], [1.5, 10.5]]
  - name: west_wards
    description: "central corridor, in and out of wards 1-4 (west) through their doors"
    closed: true
    waypoints: [[13.0, 14.8], [13.0, 15.85], [8.0, 15.85], [8.0, 20.45], [13.0, 20.45],
                [13.0, 26.15], [8.5, 26.15], [6.0, 28.6], [6.0, 23.7], [8.5, 26.15],
                [13.0, 26.15], [13.0, 31.85], [8.0, 31.85], [8.0, 36.45], [13.0, 36.45],
                [13.0, 42.15], [8.5, 42.15], [6.0, 44.6], [6.0, 39.7], [8.5, 42.15],
                [13.0, 42.15]]
  - name: east_wards
    description: "central corridor, in and out of wards 5-8 (east) through their doors"
    closed: true
    waypoints: [[13.0, 14.8], [13.0, 18.15], [17.5, 18.15], [20.0, 20.6], [20.0, 15.7],
                [17.5, 18.15], [13.0, 18.15], [13.0, 23.85], [18.0, 23.85], [18.0, 28.45],
                [13.0, 28.45], [13.0, 34.15], [17.5, 34.15], [20.0, 36.6], [20.0, 31.7],
                [17.5, 34.15], [13.0, 34.15], [13.0, 39.85], [18.0, 39.85], [18.0, 44.45],
                [13.0, 44.45]]
  - name: west_service
    description: "lobby, up the west service corridor, across the day room, down the centre"
    closed: true
    waypoints: [[1.2, 12.0], [1.2, 48.5], [13.0, 48.5], [13.0, 12.0]]
  - name: east_service
    description: "lobby, up the east service corridor, across the day room, down the centre"
    closed: true
    waypoints: [[13.0, 11.0], [24.8, 11.0], [24.8, 48.5], [13.0, 48.5]]
  - name: day_room_loop
    description: "anticlockwise round the day room"
    closed: true
    waypoints: [[2.0, 47.6], [24.0, 47.6], [24.0, 54.35], [2.0, 54.35]]
