image: map.pgm
mode: trinary
resolution: 0.3
origin: [-0.3, -0.3, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.1
