# ManiSkill's own StackPyramid-v1 (one Panda with a wrist camera, `panda_wristcam`), driven
# from a task graph: red (cubeA) next to green (cubeB), then blue (cubeC) on both.
# Success is the env's evaluate(): red within 6.2 cm of green, blue on both, blue static,
# nothing grasped.
#   goc run env=maniskill env.id=StackPyramid-v1 env.max_episode_steps=600 task=stack_pyramid
# No `scene`: the env builds its own, so this task runs in the ManiSkill world only.
name: stack_pyramid
agents:
  - {name: arm, base: [-0.615, 0.0, 0.0], reach: 0.85}
keypoints:
  red:   {object: cubeA}
  green: {object: cubeB}
  blue:  {object: cubeC}
subtasks: [move_red, move_blue]
nodes:
  - {id: grasp_red,  subtask: move_red,  constraints: [{type: grasp, keypoint: red}]}
  - {id: place_red,  subtask: move_red,  constraints: [{type: at, keypoint: red, target: green, offset: [0.0, 0.056, 0.002], tol: 0.003},
                                                       {type: release, keypoint: red}]}
  - {id: grasp_blue, subtask: move_blue, constraints: [{type: grasp, keypoint: blue}]}
  - {id: place_blue, subtask: move_blue, constraints: [{type: at, keypoint: blue, target: green, offset: [0.0, 0.028, 0.046], tol: 0.004},
                                                       {type: release, keypoint: blue}]}
edges:
  - {from: grasp_red,  to: place_red,  constraints: [{type: hold, keypoint: red}]}
  - {from: grasp_blue, to: place_blue, constraints: [{type: hold, keypoint: blue}]}
  - {from: place_red,  to: grasp_blue}
