# Named places of the hospital [m, world frame; yaw in rad, optional].
# A (lobby, west) -> B (day room, east): via the central corridor or either service
# corridor.
A: {x: 6.0, y: 11.5, description: "lobby, west, north of the waiting area"}
B: {x: 17.0, y: 51.0, description: "day room, east of the central corridor's mouth"}
entrance: {x: 13.0, y: 1.5, yaw: 1.5708, description: "main entrance, inside the south facade"}
reception: {x: 18.0, y: 5.0, yaw: 1.5708, description: "in front of the reception desk, visitor side"}
waiting_area: {x: 5.7, y: 5.75, description: "between the first two rows of waiting chairs"}
central_corridor: {x: 13.0, y: 30.0, description: "middle of the central corridor"}
service_west: {x: 1.2, y: 30.0, description: "middle of the west service corridor"}
service_east: {x: 24.8, y: 30.0, description: "middle of the east service corridor"}
day_room: {x: 13.0, y: 51.0, description: "centre of the day room"}
ward_1: {x: 6.95, y: 18.15, description: "centre of ward 1 (west)"}
ward_2: {x: 6.95, y: 26.15, description: "centre of ward 2 (west)"}
ward_3: {x: 6.95, y: 34.15, description: "centre of ward 3 (west)"}
ward_4: {x: 6.95, y: 42.15, description: "centre of ward 4 (west)"}
ward_5: {x: 19.05, y: 18.15, description: "centre of ward 5 (east)"}
ward_6: {x: 19.05, y: 26.15, description: "centre of ward 6 (east)"}
ward_7: {x: 19.05, y: 34.15, description: "centre of ward 7 (east)"}
ward_8: {x: 19.05, y: 42.15, description: "centre of ward 8 (east)"}
ward_1_door_1: {x: 11.35, y: 15.85, description: "door of ward_1 on the central corridor"}
ward_1_door_2: {x: 11.35, y: 20.45, description: "door of ward_1 on the central corridor"}
ward_2_door: {x: 11.35, y: 26.15, description: "door of ward_2 on the central corridor"}
ward_3_door_1: {x: 11.35, y: 31.85, description: "door of ward_3 on the central corridor"}
ward_3_door_2: {x: 11.35, y: 36.45, description: "door of ward_3 on the central corridor"}
ward_4_door: {x: 11.35, y: 42.15, description: "door of ward_4 on the central corridor"}
ward_5_door: {x: 14.65, y: 18.15, description: "door of ward_5 on the central corridor"}
ward_6_door_1: {x: 14.65, y: 23.85, description: "door of ward_6 on the central corridor"}
ward_6_door_2: {x: 14.65, y: 28.45, description: "door of ward_6 on the central corridor"}
ward_7_door: {x: 14.65, y: 34.15, description: "door of ward_7 on the central corridor"}
ward_8_door_1: {x: 14.65, y: 39.85, description: "door of ward_8 on the central corridor"}
ward_8_door_2: {x: 14.65, y: 44.45, description: "door of ward_8 on the central corridor"}
