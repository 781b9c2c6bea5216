# Isomorphic shrink: a straight corridor 4.2 m wide (between the walls' inner faces) and 10 m
# long. For the paper triangle D_Fmax = 4.68 m and rho_t * D_Fmax = 3.83 m, so 4.2 m gives
# rho = 0.898 in [rho_t, 1): sigma 1 with scale s = (4.2 - 1.0) / 3.677 = 0.870.
# 6 m of open space before the corridor, 8 m after it before the goal.
name: corridor
description: "Triangle of 5 through a 4.2 m x 10 m corridor (isomorphic shrink, sigma 1)"
dt: 0.1
duration: 240
formation: {shape: triangle, spacing: 1.3}
robots:
  - {nrid: 1, pose: [0.0, 0.0, 0.0]}
  - {nrid: 2, pose: [-0.919, 0.919, 0.0]}
  - {nrid: 3, pose: [-0.919, -0.919, 0.0]}
  - {nrid: 4, pose: [-1.838, 1.838, 0.0]}
  - {nrid: 5, pose: [-1.838, -1.838, 0.0]}
goal: [24.0, 0.0]
obstacles:
  - {type: wall, from: [6.0, 2.2], to: [16.0, 2.2], thickness: 0.2}
  - {type: wall, from: [6.0, -2.2], to: [16.0, -2.2], thickness: 0.2}
