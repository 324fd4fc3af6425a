image: office-1.pgm
resolution: 0.1
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
start_poses:
- [2.0500000000000003, 20.650000000000002, 0.0]
