# Formation keeping: five robots in the paper triangle drive 20 m east through open space.
# The few obstacles are far off the route (>= 7.5 m laterally, more than D_Fmax = 4.68 m from
# any slot), so the passage ahead is always open: sigma stays 0 (keep).
name: open-field
description: "Triangle of 5 drives 20 m east through open space (formation keeping, sigma 0)"
dt: 0.1
duration: 200
formation: {shape: triangle, spacing: 1.3}
robots:
  - {nrid: 1, pose: [0.0, 0.0, 0.0]}
  - {nrid: 2, pose: [-0.919, 0.919, 0.0]}
  - {nrid: 3, pose: [-0.919, -0.919, 0.0]}
  - {nrid: 4, pose: [-1.838, 1.838, 0.0]}
  - {nrid: 5, pose: [-1.838, -1.838, 0.0]}
goal: [20.0, 0.0]
obstacles:
  - {type: circle, center: [10.0, 9.0], radius: 1.0}
  - {type: rect, center: [14.0, -9.5], size: [3.0, 2.0], angle: 0.4}
  - {type: polygon, points: [[4.0, 10.0], [7.0, 10.0], [5.5, 12.5]]}
