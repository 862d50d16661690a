# A deformed world for patrol.yaml (obstacle rotated 45 degrees counter-clockwise (the paper's pi/4)): the same cells, vertices moved (mission.md).
# lpmav sim patrol.gains.json --world missions/patrol.obstacle-rotated.yaml
lpmav: 1
name: patrol-obstacle-rotated
frame: enu
map:
  boundary:
  - [0.0, 0.0]
  - [4.0, 0.0]
  - [8.0, 0.0]
  - [12.0, 0.0]
  - [12.0, 4.0]
  - [12.0, 8.0]
  - [12.0, 12.0]
  - [8.0, 12.0]
  - [4.0, 12.0]
  - [0.0, 12.0]
  - [0.0, 8.0]
  - [0.0, 4.0]
  obstacles:
  - - [6.0, 3.171573]
    - [8.828427, 6.0]
    - [6.0, 8.828427]
    - [3.171573, 6.0]
  cells:
  - - [0.0, 0.0]
    - [4.0, 0.0]
    - [6.0, 3.171573]
    - [0.0, 4.0]
  - - [4.0, 0.0]
    - [8.0, 0.0]
    - [8.828427, 6.0]
    - [6.0, 3.171573]
  - - [8.0, 0.0]
    - [12.0, 0.0]
    - [12.0, 4.0]
    - [8.828427, 6.0]
  - - [0.0, 4.0]
    - [6.0, 3.171573]
    - [3.171573, 6.0]
    - [0.0, 8.0]
  - - [8.828427, 6.0]
    - [12.0, 4.0]
    - [12.0, 8.0]
    - [6.0, 8.828427]
  - - [0.0, 8.0]
    - [3.171573, 6.0]
    - [4.0, 12.0]
    - [0.0, 12.0]
  - - [3.171573, 6.0]
    - [6.0, 8.828427]
    - [8.0, 12.0]
    - [4.0, 12.0]
  - - [6.0, 8.828427]
    - [12.0, 8.0]
    - [12.0, 12.0]
    - [8.0, 12.0]
objective:
  patrol_cells: [0, 1, 2, 4, 7, 6, 5, 3]
vehicle: {order: 2, max_speed: 1.0, max_accel: 2.0, altitude: 1.5, clearance: 0.3}
controller:
  c_b: [0.5, 1.0]
  c_v: [0.05, 1.0]
  c_dyn: 1.0
  w_b: 1.0
  w_l: 5.0
