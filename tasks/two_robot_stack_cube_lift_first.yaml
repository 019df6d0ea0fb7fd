# ManiSkill's own TwoRobotStackCube-v1 with a graph that clears the goal first: the blue cube
# (cubeA, which the env lays beside the red/white target) is lifted off the table, the green
# one (cubeB) is put on the target by a distance to its centre, then blue goes on green.
# Success is the env's evaluate(): cubeA on cubeB, cubeB on the target, neither grasped.
#   goc run env=maniskill env.id=TwoRobotStackCube-v1 env.max_episode_steps=800 \
#     task=two_robot_stack_cube_lift_first
# No `scene`: the env builds its own, so this task runs in the ManiSkill world only.
name: two_robot_stack_cube_lift_first
agents:
  - {name: left,  base: [0.0, -0.75, 0.0], reach: 0.85}
  - {name: right, base: [0.0,  0.75, 0.0], reach: 0.85}
keypoints:
  cubeA: {object: cubeA}
  cubeB: {object: cubeB}
  goal:  {object: goal_region}
subtasks: [move_b, move_a]
nodes:
  - {id: grasp_a, subtask: move_a, constraints: [{type: grasp, keypoint: cubeA}]}
  - {id: lift_a,  subtask: move_a, constraints: [{type: height, keypoint: cubeA, min: 0.12}]}
  - {id: grasp_b, subtask: move_b, constraints: [{type: grasp, keypoint: cubeB}]}
  - {id: place_b, subtask: move_b, constraints: [{type: distance, keypoint: cubeB, other: goal, max: 0.035},
                                                 {type: release, keypoint: cubeB}]}
  - {id: place_a, subtask: move_a, constraints: [{type: above, keypoint: cubeA, target: cubeB, height: 0.04, tol: 0.008},
                                                 {type: release, keypoint: cubeA}]}
edges:
  - {from: grasp_a, to: lift_a,  constraints: [{type: hold, keypoint: cubeA}]}
  - {from: lift_a,  to: place_a, constraints: [{type: hold, keypoint: cubeA}]}
  - {from: grasp_b, to: place_b, constraints: [{type: hold, keypoint: cubeB}]}
  - {from: lift_a,  to: place_b}
  - {from: place_b, to: place_a}
