# A deformed world for patrol.yaml (outer walls moved: east wall 1.5 m out, south wall 1 m out): the same cells, vertices moved (mission.md).
# lpmav sim patrol.gains.json --world missions/patrol.walls-moved.yaml
lpmav: 1
name: patrol-walls-moved
frame: enu
map:
  boundary:
  - [0.0, -1.0]
  - [4.0, -1.0]
  - [8.0, -1.0]
  - [13.5, -1.0]
  - [13.5, 4.0]
  - [13.5, 8.0]
  - [13.5, 12.0]
  - [8.0, 12.0]
  - [4.0, 12.0]
  - [0.0, 12.0]
  - [0.0, 8.0]
  - [0.0, 4.0]
  obstacles:
  - - [4.0, 4.0]
    - [8.0, 4.0]
    - [8.0, 8.0]
    - [4.0, 8.0]
  cells:
  - - [0.0, -1.0]
    - [4.0, -1.0]
    - [4.0, 4.0]
    - [0.0, 4.0]
  - - [4.0, -1.0]
    - [8.0, -1.0]
    - [8.0, 4.0]
    - [4.0, 4.0]
  - - [8.0, -1.0]
    - [13.5, -1.0]
    - [13.5, 4.0]
    - [8.0, 4.0]
  - - [0.0, 4.0]
    - [4.0, 4.0]
    - [4.0, 8.0]
    - [0.0, 8.0]
  - - [8.0, 4.0]
    - [13.5, 4.0]
    - [13.5, 8.0]
    - [8.0, 8.0]
  - - [0.0, 8.0]
    - [4.0, 8.0]
    - [4.0, 12.0]
    - [0.0, 12.0]
  - - [4.0, 8.0]
    - [8.0, 8.0]
    - [8.0, 12.0]
    - [4.0, 12.0]
  - - [8.0, 8.0]
    - [13.5, 8.0]
    - [13.5, 12.0]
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
