# TwoRobotStackCube-v1 as in two_robot_stack_cube.yaml, but the green cube is placed by a
# `distance` constraint (within 5 cm of the goal region) instead of `at`: the waypoint problem
# chooses where in that ball to put it, which tests that it chooses where the arm can reach.
#   goc run env=maniskill env.id=TwoRobotStackCube-v1 env.max_episode_steps=800 task=two_robot_stack_cube_distance
# No `scene`: the env builds its own, so this task runs in the ManiSkill world only.
name: two_robot_stack_cube_distance
agents:
  - {name: left,  base: [0.0, -0.75, 0.0], reach: 0.85}
  - {name: right, base: [0.0,  0.75, 0.0], reach: 0.85}
keypoints:
  cubeA: {object: cubeA}
  cubeB: {object: cubeB}
  goal:  {object: goal_region}
subtasks: [move_b, move_a]
nodes:
  - {id: grasp_b, subtask: move_b, constraints: [{type: grasp, keypoint: cubeB}]}
  - {id: place_b, subtask: move_b, constraints: [{type: distance, keypoint: cubeB, other: goal, min: 0.0, max: 0.05},
                                                 {type: release, keypoint: cubeB}]}
  - {id: grasp_a, subtask: move_a, constraints: [{type: grasp, keypoint: cubeA}]}
  - {id: place_a, subtask: move_a, constraints: [{type: above, keypoint: cubeA, target: cubeB, height: 0.04, tol: 0.008},
                                                 {type: release, keypoint: cubeA}]}
edges:
  - {from: grasp_b, to: place_b, constraints: [{type: hold, keypoint: cubeB}]}
  - {from: grasp_a, to: place_a, constraints: [{type: hold, keypoint: cubeA}]}
  - {from: place_b, to: place_a}
