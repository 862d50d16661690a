# The L-shaped room of lroom.yaml patrolled round its pillar, on the defaults (no controller
# block): every cell on the loop certifies progress to the next one.
lpmav: 1
name: lroom_patrol
frame: enu
map:
  boundary: [[0, 0], [12, 0], [12, 6], [6, 6], [6, 12], [0, 12]]
  obstacles:
    - [[2.5, 2.5], [3.5, 2.5], [3.5, 3.5], [2.5, 3.5]]
  cells: auto
objective:
  patrol: [[1.5, 1.5], [4.5, 1.5], [4.5, 4.5], [1.5, 4.5]]
vehicle:
  order: 1
  max_speed: 1.0
  clearance: 0.3
