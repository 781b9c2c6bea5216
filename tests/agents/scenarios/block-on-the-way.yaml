# A 3 m x 3 m block square on the straight way to the goal, open ground on both sides, no
# route. Beside the block's corner its far face is seen edge-on and its hits split into
# clusters with no beam between them; read as gaps, they used to end the run "blocked" (the
# leader steered into the corner, then found no opening beside a path running between them).
description: a big block straight on the way to the goal
dt: 0.1
duration: 400
formation:
  shape: triangle
  spacing: 1.3
goal:
- 24.0
- 0.0
name: block-on-the-way
obstacles:
- angle: 0.0
  center:
  - 12.0
  - 0.0
  size:
  - 3.0
  - 3.0
  type: rect
robots:
- nrid: 1
  pose:
  - 0.0
  - 0.0
  - 0.0
- nrid: 2
  pose:
  - -0.919
  - 0.919
  - 0.0
- nrid: 3
  pose:
  - -0.919
  - -0.919
  - 0.0
- nrid: 4
  pose:
  - -1.838
  - 1.838
  - 0.0
- nrid: 5
  pose:
  - -1.838
  - -1.838
  - 0.0
