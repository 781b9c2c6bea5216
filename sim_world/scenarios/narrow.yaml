# Heterogeneous change: a corridor 2.6 m wide and 10 m long. 2.6 m < rho_t * D_Fmax = 3.83 m,
# so shrinking is not enough (the shrunk triangle would put robots closer than d_r' = 1.0 m);
# of the library shapes only the column (1.0 m wide) fits: sigma 2. The column is 5.2 m long;
# the goal is 9 m past the exit so the formation can restore the triangle before it.
name: narrow
description: "Triangle of 5 through a 2.6 m x 10 m passage (change to a column, sigma 2)"
dt: 0.1
duration: 240
formation: {shape: triangle, spacing: 1.3}
robots:
  - {nrid: 1, pose: [0.0, 0.0, 0.0]}
  - {nrid: 2, pose: [-0.919, 0.919, 0.0]}
  - {nrid: 3, pose: [-0.919, -0.919, 0.0]}
  - {nrid: 4, pose: [-1.838, 1.838, 0.0]}
  - {nrid: 5, pose: [-1.838, -1.838, 0.0]}
goal: [25.0, 0.0]
obstacles:   # two long blocks; the passage is between their inner faces y = -1.3 .. 1.3
  - {type: rect, center: [11.0, 2.3], size: [10.0, 2.0], angle: 0.0}
  - {type: rect, center: [11.0, -2.3], size: [10.0, 2.0], angle: 0.0}
