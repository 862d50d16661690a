# A deformed world for patrol.yaml (obstacle enlarged by 20 % about its centre): the same cells, vertices moved (mission.md).
# lpmav sim patrol.gains.json --world missions/patrol.obstacle-enlarged.yaml
lpmav: 1
name: patrol-obstacle-enlarged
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
  - - [3.6, 3.6]
    - [8.4, 3.6]
    - [8.4, 8.4]
    - [3.6, 8.4]
  cells:
  - - [0.0, 0.0]
    - [4.0, 0.0]
    - [3.6, 3.6]
    - [0.0, 4.0]
  - - [4.0, 0.0]
    - [8.0, 0.0]
    - [8.4, 3.6]
    - [3.6, 3.6]
  - - [8.0, 0.0]
    - [12.0, 0.0]
    - [12.0, 4.0]
    - [8.4, 3.6]
  - - [0.0, 4.0]
    - [3.6, 3.6]
    - [3.6, 8.4]
    - [0.0, 8.0]
  - - [8.4, 3.6]
    - [12.0, 4.0]
    - [12.0, 8.0]
    - [8.4, 8.4]
  - - [0.0, 8.0]
    - [3.6, 8.4]
    - [4.0, 12.0]
    - [0.0, 12.0]
  - - [3.6, 8.4]
    - [8.4, 8.4]
    - [8.0, 12.0]
    - [4.0, 12.0]
  - - [8.4, 8.4]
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
