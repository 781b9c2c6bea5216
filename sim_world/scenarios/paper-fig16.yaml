# The paper's §5.1 experiment (Fig. 16): five robots in a triangle cross zones A-E in order,
# from (0, 0) to (25, 25): A wide (keep), B shrink only (sigma 1), C column only (sigma 2),
# D wide (restore, sigma 0), E small scattered posts (sigma 3).
#
# Numbers of the paper triangle (library_shape("triangle", 5, 1.3), d_r' = 0.4 + 2 * 0.3 = 1.0):
#   W_c = 3.677 m, D_Fmax = W_c + d_r' = 4.677 m, s_min = 1/1.3, rho_t = 0.8186, so
#   keep for a passage >= 4.68 m, isomorphic shrink for 3.83 <= passage < 4.68 m,
#   column for 1.0 <= passage < 3.83 m, blocked below 1.0 m.
#
# zone  paper                     here (free width across the route)   expected
#  A    7 m                       7.0 m   (walls)                       keep       rho 1.50
#  B    5.6 m                     4.2 m   (walls)                       shrink     rho 0.898, s 0.870
#  C    3 m                       3.0 m   (wall + island block)         column     rho 0.641
#  D    7 m                       7.0 m   (island block + wall)         keep       rho 1.50
#  E    posts, gaps of 5 m        posts r 0.15 m on a 2.0 m grid,       scatter
#                                 1.7 m between post surfaces
# Why B and E differ: with our width definitions (DESIGN.md §4) the formation is
# D_Fmax = 4.68 m wide, so the paper's 5.6 m passage would not force a shrink (rho = 1.2 -> keep),
# and posts 5 m apart leave gaps wider than D_Fmax, which is not a scattered field by eq. 32
# (the whole triangle would fit through one gap). 4.2 m sits in the middle of the shrink band;
# 1.7 m gaps pass one robot (d_r' = 1.0) with 0.35 m to spare on each side.
#
# Layout (route = turn points plus the zone centres; every zone is 7-8 m long so the whole
# formation, even the 5.2 m column, fits inside, and >= 5 m of open space separates the end of
# one zone from the start of the next narrowing, so the restore rule can act between them):
#   (0,0) -E-> A x 5..12 -> turn (17,0) -N-> B y 6..13 -> turn (17,18) -W-> C x 11..3
#   -> turn (-2,18) -N-> turn (-2,25) -E-> D x 4..12 -> E posts x 17.2..21.2 -> goal (25,25)
# Path length 88 m (about 200-250 s at 0.4-0.5 m/s). The connecting stretches are open space;
# the block between C and D fills what would otherwise be a spurious 2 m channel.
name: paper-fig16
description: "Paper §5.1 / Fig. 16: triangle of 5 through zones A-E (keep, shrink, column, restore, scatter) to (25, 25)"
dt: 0.1
duration: 600
swarm_id: default
robot:
  wheel_radius: 0.05
  half_axle: 0.15
  encoder_lines: 1024
  width: 0.4
  safety: 0.3
  v_max: 0.7
  w_max: 1.0
  lidar: {beams: 360, range: 8.0, fov: 6.283185, noise: 0.0}
formation: {shape: triangle, spacing: 1.3}
robots:                           # already in the triangle's slots, heading to the first waypoint
  - {nrid: 1, pose: [0.0, 0.0, 0.0]}
  - {nrid: 2, pose: [-0.919, 0.919, 0.0]}
  - {nrid: 3, pose: [-0.919, -0.919, 0.0]}
  - {nrid: 4, pose: [-1.838, 1.838, 0.0]}
  - {nrid: 5, pose: [-1.838, -1.838, 0.0]}
route:
  - [8.5, 0.0]      # A centre
  - [17.0, 0.0]     # turn north
  - [17.0, 9.5]     # B centre
  - [17.0, 18.0]    # turn west
  - [7.0, 18.0]     # C centre
  - [-2.0, 18.0]    # turn north
  - [-2.0, 25.0]    # turn east
  - [8.0, 25.0]     # D centre
  - [19.2, 25.0]    # E centre
goal: [25.0, 25.0]
goal_tolerance: 0.3
obstacles:
  # A: 7.0 m between the inner faces (y = -3.5 .. 3.5), x 5..12
  - {type: wall, from: [5.0, 3.6], to: [12.0, 3.6], thickness: 0.2}
  - {type: wall, from: [5.0, -3.6], to: [12.0, -3.6], thickness: 0.2}
  # B: 4.2 m between the inner faces (x = 14.9 .. 19.1), y 6..13
  - {type: wall, from: [14.8, 6.0], to: [14.8, 13.0], thickness: 0.2}
  - {type: wall, from: [19.2, 6.0], to: [19.2, 13.0], thickness: 0.2}
  # C: 3.0 m between the wall's inner face (y = 16.5) and the block (y = 19.5), x 3..11
  - {type: wall, from: [11.0, 16.4], to: [3.0, 16.4], thickness: 0.2}
  # the block between C and D: x 3..12, y 19.5..21.5
  - {type: rect, center: [7.5, 20.5], size: [9.0, 2.0], angle: 0.0}
  # D: 7.0 m between the block (y = 21.5) and the wall's inner face (y = 28.5), x 4..12
  - {type: wall, from: [4.0, 28.6], to: [12.0, 28.6], thickness: 0.2}
  # E: posts of radius 0.15 m on a 2.0 m grid: rows x = 17.2, 19.2, 21.2; y = 25 +- 1, 3, 5
  - {type: circle, center: [17.2, 20.0], radius: 0.15}
  - {type: circle, center: [17.2, 22.0], radius: 0.15}
  - {type: circle, center: [17.2, 24.0], radius: 0.15}
  - {type: circle, center: [17.2, 26.0], radius: 0.15}
  - {type: circle, center: [17.2, 28.0], radius: 0.15}
  - {type: circle, center: [17.2, 30.0], radius: 0.15}
  - {type: circle, center: [19.2, 20.0], radius: 0.15}
  - {type: circle, center: [19.2, 22.0], radius: 0.15}
  - {type: circle, center: [19.2, 24.0], radius: 0.15}
  - {type: circle, center: [19.2, 26.0], radius: 0.15}
  - {type: circle, center: [19.2, 28.0], radius: 0.15}
  - {type: circle, center: [19.2, 30.0], radius: 0.15}
  - {type: circle, center: [21.2, 20.0], radius: 0.15}
  - {type: circle, center: [21.2, 22.0], radius: 0.15}
  - {type: circle, center: [21.2, 24.0], radius: 0.15}
  - {type: circle, center: [21.2, 26.0], radius: 0.15}
  - {type: circle, center: [21.2, 28.0], radius: 0.15}
  - {type: circle, center: [21.2, 30.0], radius: 0.15}
faults: []
