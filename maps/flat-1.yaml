image: flat-1.pgm
resolution: 0.1
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
start_poses:
- [7.050000000000001, 2.85, 0.0]
