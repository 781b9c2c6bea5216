name: polygons-route
description: "a triangle of 5 along a route past four polygons and three posts (the way between two polygons is seen end-on from some places)"
dt: 0.1
duration: 500
formation: {shape: triangle, spacing: 1.2}
robots:
  - {nrid: 1, pose: [0.0, 0.0, 0.0]}
  - {nrid: 2, pose: [-0.85, 0.85, 0.0]}
  - {nrid: 3, pose: [-0.85, -0.85, 0.0]}
  - {nrid: 4, pose: [-1.7, 1.7, 0.0]}
  - {nrid: 5, pose: [-1.7, -1.7, 0.0]}
route: [[12.0, 0.0], [14.0, 12.0]]
goal: [26.0, 14.0]
obstacles:
  - {type: polygon, points: [[6, 3], [10, 2.5], [9, 6]]}
  - {type: polygon, points: [[6, -3], [10, -2.2], [8, -6]]}
  - {type: polygon, points: [[11, 5], [13, 4.5], [12.5, 8], [10.5, 8]]}
  - {type: polygon, points: [[15.5, 4], [18, 5], [17, 9], [15.3, 8]]}
  - {type: circle, center: [20, 13], radius: 0.3}
  - {type: circle, center: [21, 15.2], radius: 0.3}
  - {type: circle, center: [22.5, 13.8], radius: 0.3}
