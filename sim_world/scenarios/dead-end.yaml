# Blocked: a U-shaped dead end across the route, open toward the robots. Inside, the U is
# 6.0 m wide (>= D_Fmax = 4.68 m: keep while entering) and 10 m deep; its back wall has one slit
# of 0.6 m, narrower than a single robot's theoretical width d_r' = 1.0 m (the body alone, 0.4 m,
# would fit: the formation must not try). No gap >= 1.0 m exists across the route, so the
# formation must stop and report "blocked"; the goal behind the wall is never reached.
name: dead-end
description: "Triangle of 5 drives into a U-shaped dead end (0.6 m slit): must stop blocked"
dt: 0.1
duration: 120
formation: {shape: triangle, spacing: 1.3}
robots:
  - {nrid: 1, pose: [0.0, 0.0, 0.0]}
  - {nrid: 2, pose: [-0.919, 0.919, 0.0]}
  - {nrid: 3, pose: [-0.919, -0.919, 0.0]}
  - {nrid: 4, pose: [-1.838, 1.838, 0.0]}
  - {nrid: 5, pose: [-1.838, -1.838, 0.0]}
goal: [20.0, 0.0]
obstacles:
  - {type: wall, from: [4.0, 3.1], to: [14.1, 3.1], thickness: 0.2}     # left side, inner y = 3.0
  - {type: wall, from: [4.0, -3.1], to: [14.1, -3.1], thickness: 0.2}   # right side, inner y = -3.0
  - {type: wall, from: [14.0, 3.2], to: [14.0, 0.3], thickness: 0.2}    # back wall, upper half
  - {type: wall, from: [14.0, -0.3], to: [14.0, -3.2], thickness: 0.2}  # back wall, lower half
