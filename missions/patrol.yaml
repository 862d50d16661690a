# Paper, Section V-B: a room with a central obstacle, patrolled counter-clockwise by an order-2
# (acceleration-commanded) vehicle: 1 m/s, 2 m/s^2, 0.3 m from walls. Worlds: patrol.*.yaml.
lpmav: 1
name: patrol
frame: enu
map:
  boundary:
  - [0, 0]
  - [4, 0]
  - [8, 0]
  - [12, 0]
  - [12, 4]
  - [12, 8]
  - [12, 12]
  - [8, 12]
  - [4, 12]
  - [0, 12]
  - [0, 8]
  - [0, 4]
  obstacles:
  - - [4, 4]
    - [8, 4]
    - [8, 8]
    - [4, 8]
  cells:
  - - [0, 0]
    - [4, 0]
    - [4, 4]
    - [0, 4]
  - - [4, 0]
    - [8, 0]
    - [8, 4]
    - [4, 4]
  - - [8, 0]
    - [12, 0]
    - [12, 4]
    - [8, 4]
  - - [0, 4]
    - [4, 4]
    - [4, 8]
    - [0, 8]
  - - [8, 4]
    - [12, 4]
    - [12, 8]
    - [8, 8]
  - - [0, 8]
    - [4, 8]
    - [4, 12]
    - [0, 12]
  - - [4, 8]
    - [8, 8]
    - [8, 12]
    - [4, 12]
  - - [8, 8]
    - [12, 8]
    - [12, 12]
    - [8, 12]
objective:
  patrol_cells: [0, 1, 2, 4, 7, 6, 5, 3]
vehicle: {order: 2, max_speed: 1.0, max_accel: 2.0, altitude: 1.5, clearance: 0.3}
controller:
  c_b: [0.5, 1.0]
  c_v: [0.05, 1.0]
  c_dyn: 1.0
  w_b: 1.0
  w_l: 5.0
