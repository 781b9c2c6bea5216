# Seven robots in the paper's triangle meet narrow's 2.6 m x 10 m passage: only the column
# fits (sigma 2). Before followers steered by the formation leader while taking up a new
# formation, the column of seven took 390 s to form and cross; 250 s is the bound here.
name: seven-into-column
description: "Triangle of 7 through a 2.6 m x 10 m passage (column of 7)"
dt: 0.1
duration: 250
formation: {shape: triangle, spacing: 1.3}
robots:
  - {nrid: 1, pose: [0.0, 0.0, 0.0]}
  - {nrid: 2, pose: [-0.919, 0.919, 0.0]}
  - {nrid: 3, pose: [-0.919, -0.919, 0.0]}
  - {nrid: 4, pose: [-1.838, 1.838, 0.0]}
  - {nrid: 5, pose: [-1.838, -1.838, 0.0]}
  - {nrid: 6, pose: [-2.757, 2.757, 0.0]}
  - {nrid: 7, pose: [-2.757, -2.757, 0.0]}
goal: [25.0, 0.0]
obstacles:
  - {type: rect, center: [11.0, 2.3], size: [10.0, 2.0], angle: 0.0}
  - {type: rect, center: [11.0, -2.3], size: [10.0, 2.0], angle: 0.0}
