# The office robot's egocentric RGB camera (egomod.sim.camera.CameraConfig). Units in the
# key names; a missing key takes the default, an unknown key is an error. A site without a
# camera.yaml uses the defaults (these same values).
height_m: 1.0          # optical centre above the floor
pitch_rad: 0.1         # tilted down by 5.7 degrees
hfov_rad: 1.5707963267948966   # 90 degrees horizontal field of view
width_px: 128
height_px: 128
max_range_m: 12.0      # nothing farther is drawn or counted as observed
