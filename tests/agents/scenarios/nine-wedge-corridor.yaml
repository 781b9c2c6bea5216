# Nine robots in a wedge (chains two deep) meet a 5.8 m corridor: the wedge is 7.8 m wide
# and cannot shrink enough, so it turns into a column of nine (sigma 2). Before followers
# steered by the formation leader while taking up a new formation, the nine never formed
# the column (robots turning back for predecessors themselves out of place).
name: nine-wedge-corridor
description: "Wedge of 9 into a column through a 5.8 m corridor"
dt: 0.1
duration: 300
formation: {shape: wedge, spacing: 1.2}
robots:
  - {nrid: 1, pose: [0.0, 0.0, 0.0]}
  - {nrid: 2, pose: [-0.85, 0.85, 0.0]}
  - {nrid: 3, pose: [-0.85, -0.85, 0.0]}
  - {nrid: 4, pose: [-1.7, 1.7, 0.0]}
  - {nrid: 5, pose: [-1.7, -1.7, 0.0]}
  - {nrid: 6, pose: [-2.55, 2.55, 0.0]}
  - {nrid: 7, pose: [-2.55, -2.55, 0.0]}
  - {nrid: 8, pose: [-3.4, 3.4, 0.0]}
  - {nrid: 9, pose: [-3.4, -3.4, 0.0]}
goal: [34.0, 0.0]
obstacles:
  - {type: wall, from: [10.0, 3.0], to: [20.0, 3.0], thickness: 0.2}
  - {type: wall, from: [10.0, -3.0], to: [20.0, -3.0], thickness: 0.2}
