name: z-corridor
description: "a corridor 2.6 m wide with two turns (right, then left)"
dt: 0.1
duration: 600
formation: {shape: triangle, spacing: 1.3}
robots:
  - {nrid: 1, pose: [0.0, 0.0, 0.0]}
  - {nrid: 2, pose: [-0.919, 0.919, 0.0]}
  - {nrid: 3, pose: [-0.919, -0.919, 0.0]}
  - {nrid: 4, pose: [-1.838, 1.838, 0.0]}
  - {nrid: 5, pose: [-1.838, -1.838, 0.0]}
goal: [24.0, -8.0]
route: [[8.0, 0.0], [11.0, 0.0], [11.0, -8.0], [18.0, -8.0]]
obstacles:
  - {type: wall, from: [5.0, 1.3], to: [12.3, 1.3], thickness: 0.2}
  - {type: wall, from: [5.0, -1.3], to: [9.7, -1.3], thickness: 0.2}
  - {type: wall, from: [12.3, 1.3], to: [12.3, -6.7], thickness: 0.2}
  - {type: wall, from: [9.7, -1.3], to: [9.7, -9.3], thickness: 0.2}
  - {type: wall, from: [12.3, -6.7], to: [19.0, -6.7], thickness: 0.2}
  - {type: wall, from: [9.7, -9.3], to: [19.0, -9.3], thickness: 0.2}
