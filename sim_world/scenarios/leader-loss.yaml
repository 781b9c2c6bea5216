# Leader loss mid-route: the corridor mission, with the formation leader (nRID 1) killed
# (SIGKILL) at t = 30 s, while the triangle is shrunk inside the 4.2 m corridor. The lowest
# live nRID (2) must take the mission over with a higher epoch and bring the four survivors to
# the goal; robot 1 stays in the corridor as a stopped body the others must pass.
name: leader-loss
description: "Corridor mission; the leader is killed at t = 30 s inside the corridor (succession)"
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
  - {type: wall, from: [6.0, 2.2], to: [16.0, 2.2], thickness: 0.2}
  - {type: wall, from: [6.0, -2.2], to: [16.0, -2.2], thickness: 0.2}
faults:
  - {at: 30.0, robot: 1, action: kill}
