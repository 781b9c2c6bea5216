# Formation initialisation (paper §5.1, Fig. 10-12): five robots start at random poses in a
# 10 m x 10 m area (centres >= 1.0 m apart, headings uniform) and must form the triangle on
# their way to a goal 15 m east of the area's centre. No obstacles. `--seed` changes the draw.
name: formation-init
description: "5 robots from random poses in a 10 x 10 m area form the triangle, goal 15 m away"
seed: 7
dt: 0.1
duration: 300
formation: {shape: triangle, spacing: 1.3}
random_robots: {count: 5, area: [-5.0, -5.0, 5.0, 5.0], min_separation: 1.0}
goal: [15.0, 0.0]
