# Scattered obstacles: three rows of posts (radius 0.15 m, 0.3 m wide <= d_r' = 1.0 m) on a
# 2.0 m grid across the route, 10 m wide: the gaps between post surfaces are 1.7 m, narrower
# than D_Fmax = 4.68 m (eq. 32) but wide enough for one robot (d_r' = 1.0 m) with 0.35 m to spare
# on each side: sigma 3, each robot avoids the posts locally. The route line (y = 0) runs
# between the posts at y = -1 and y = 1. 9 m open before the field, 8 m after it.
name: scattered
description: "Triangle of 5 through a field of small posts on a 2 m grid (scatter, sigma 3)"
dt: 0.1
duration: 240
formation: {shape: triangle, spacing: 1.3}
robots:
  - {nrid: 1, pose: [0.0, 0.0, 0.0]}
  - {nrid: 2, pose: [-0.919, 0.919, 0.0]}
  - {nrid: 3, pose: [-0.919, -0.919, 0.0]}
  - {nrid: 4, pose: [-1.838, 1.838, 0.0]}
  - {nrid: 5, pose: [-1.838, -1.838, 0.0]}
goal: [21.0, 0.0]
obstacles:
  - {type: circle, center: [9.0, -5.0], radius: 0.15}
  - {type: circle, center: [9.0, -3.0], radius: 0.15}
  - {type: circle, center: [9.0, -1.0], radius: 0.15}
  - {type: circle, center: [9.0, 1.0], radius: 0.15}
  - {type: circle, center: [9.0, 3.0], radius: 0.15}
  - {type: circle, center: [9.0, 5.0], radius: 0.15}
  - {type: circle, center: [11.0, -5.0], radius: 0.15}
  - {type: circle, center: [11.0, -3.0], radius: 0.15}
  - {type: circle, center: [11.0, -1.0], radius: 0.15}
  - {type: circle, center: [11.0, 1.0], radius: 0.15}
  - {type: circle, center: [11.0, 3.0], radius: 0.15}
  - {type: circle, center: [11.0, 5.0], radius: 0.15}
  - {type: circle, center: [13.0, -5.0], radius: 0.15}
  - {type: circle, center: [13.0, -3.0], radius: 0.15}
  - {type: circle, center: [13.0, -1.0], radius: 0.15}
  - {type: circle, center: [13.0, 1.0], radius: 0.15}
  - {type: circle, center: [13.0, 3.0], radius: 0.15}
  - {type: circle, center: [13.0, 5.0], radius: 0.15}
