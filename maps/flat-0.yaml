image: flat-0.pgm
resolution: 0.1
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
start_poses:
- [2.25, 3.45, 0.0]
