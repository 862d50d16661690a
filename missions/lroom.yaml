# A new user's first mission, on the defaults: an L-shaped room 12 m x 12 m with one 1 m pillar,
# cells decomposed automatically, a goal in the east wing, a vehicle keeping 0.3 m from walls,
# and no controller block (the progress-first LP of lp.md certifies that the vehicle leaves every
# cell). Patrol variant: lroom_patrol.yaml.
lpmav: 1
name: lroom
frame: enu
map:
  boundary: [[0, 0], [12, 0], [12, 6], [6, 6], [6, 12], [0, 12]]
  obstacles:
    - [[2.5, 2.5], [3.5, 2.5], [3.5, 3.5], [2.5, 3.5]]
  cells: auto
objective:
  goal: [11, 3]
vehicle:
  order: 1
  max_speed: 1.0
  clearance: 0.3
