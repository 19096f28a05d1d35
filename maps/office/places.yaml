# Named places of the office [m, world frame; yaw in rad, optional].
# A (room) -> B (corridor): through door_west about 10.0 m, through door_east about 13.3 m
# (straight-line legs via the door centres), so the west door is ~25 % shorter.
A: {x: 4.5, y: 6.0, yaw: -1.5708, description: "main room, west of the centre"}
B: {x: 7.5, y: 1.35, yaw: 0.0, description: "corridor, middle"}
door_west: {x: 1.8, y: 2.85, description: "west door between room and corridor (1.2 m)"}
door_east: {x: 12.2, y: 2.85, description: "east door between room and corridor (1.2 m)"}
room_centre: {x: 7.0, y: 6.0, description: "centre of the main room"}
corridor_centre: {x: 7.0, y: 1.35, description: "centre of the corridor"}
