# An office floor, 30 m x 20 m, with cells decomposed automatically: three offices along the
# north wall (their partitions are notches of the outer wall), each with a 1.5 m doorway in its
# front wall, a meeting room in the open-plan area and two pillars. The vehicle flies from
# anywhere on the floor to the goal in the north-east office.
lpmav: 1
name: office
frame: enu
map:
  boundary: [[0, 0], [30, 0], [30, 20],
             [20.15, 20], [20.15, 14], [19.85, 14], [19.85, 20],
             [10.15, 20], [10.15, 14], [9.85, 14], [9.85, 20],
             [0, 20]]
  obstacles:
    - [[12, 4], [18, 4], [18, 8], [12, 8]]           # meeting room
    - [[5, 6], [6, 6], [6, 7], [5, 7]]               # pillars
    - [[24, 6], [25, 6], [25, 7], [24, 7]]
    - [[1.5, 12], [7.5, 12], [7.5, 12.3], [1.5, 12.3]]     # office front walls, a doorway
    - [[12.5, 12], [17.5, 12], [17.5, 12.3], [12.5, 12.3]]  # at each end
    - [[22.5, 12], [28.5, 12], [28.5, 12.3], [22.5, 12.3]]
  cells: auto
  max_cell_size: 5.0
objective:
  goal: [27, 17]
vehicle:
  order: 1
  max_speed: 1.0
  altitude: 1.5
  clearance: 0.25
controller:
  c_b: 0.5
  c_v: 0.1
  w_b: 1.0
  w_l: 20.0
