# A 3 m block straight on the way to the goal, no route around it. Beside the block its face
# runs nearly along the leader's beams and breaks into clusters; the leader used to take the
# gaps between them for passages, steer onto the face and stop "blocked" (4 of 7 such blocks).
name: block-on-the-way
description: "A 3 x 3 m block dead ahead, no route: the formation passes beside it"
dt: 0.1
duration: 300
formation: {shape: triangle, spacing: 1.3}
robots:
  - {nrid: 1, pose: [0.0, 0.0, 0.0]}
  - {nrid: 2, pose: [-0.919, 0.919, 0.0]}
  - {nrid: 3, pose: [-0.919, -0.919, 0.0]}
  - {nrid: 4, pose: [-1.838, 1.838, 0.0]}
  - {nrid: 5, pose: [-1.838, -1.838, 0.0]}
goal: [24.0, 0.0]
obstacles:
  - {type: rect, center: [12.0, 0.0], size: [3.0, 3.0], angle: 0.0}
