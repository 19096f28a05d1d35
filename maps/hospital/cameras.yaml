# Static external cameras of the hospital (egomod.sim.detections.load_cameras), the paper's
# §V-B setup: three fixed cameras whose person detections are fused into a MoD and compared
# with the MoD of the simulator's own positions. Positions [m], headings in degrees
# counter-clockwise from +x, horizontal field of view in degrees, range [m], per-frame
# detection probability, position noise std [m] (a detector plus depth lifting).
cameras:
  - {name: lobby,    x: 0.6,  y: 0.6,  yaw_deg: 45,  hfov_deg: 100, max_range: 25,
     p_detect: 0.85, noise_std: 0.15}
  - {name: corridor, x: 13.0, y: 14.4, yaw_deg: 90,  hfov_deg: 60,  max_range: 34,
     p_detect: 0.85, noise_std: 0.15}
  - {name: day_room, x: 25.4, y: 55.4, yaw_deg: 225, hfov_deg: 100, max_range: 25,
     p_detect: 0.85, noise_std: 0.15}
