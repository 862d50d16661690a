# The room the SITL tests fly (issue 15's measurements): 16 m x 12 m, one pillar, goal (11, 6).
# Order 1, 1 m/s, 0.3 m clearance, c_b 0.2 (with c_b 0.2 the band holds through a 3 s
# GUID_TIMEOUT cut: c_b * timeout <= 1, README "Known limits").
lpmav: 1
name: sitl-room
frame: enu
map:
  boundary: [[0, 0], [16, 0], [16, 12], [0, 12]]
  obstacles:
    - [[6.5, 4.5], [7.5, 4.5], [7.5, 7.5], [6.5, 7.5]]
  cells: auto
  max_cell_size: 6.0
objective:
  goal: [11, 6]
vehicle:
  order: 1
  max_speed: 1.0
  altitude: 1.5
  clearance: 0.3
controller:
  c_b: 0.2
  c_v: 0.1
  w_b: 1.0
  w_l: 20.0
