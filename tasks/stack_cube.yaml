# ManiSkill's own StackCube-v1 (one Panda), driven from a task graph: the red cube (cubeA)
# (4 cm) onto the green one (cubeB). Success is the env's evaluate(): red's centre within
# 3.3 cm of green's across (half the diagonal + 5 mm) and 4 cm (within 5 mm) above it, red
# static and not grasped.
#   goc run env=maniskill env.id=StackCube-v1 env.max_episode_steps=300 task=stack_cube
# No `scene`: the env builds its own, so this task runs in the ManiSkill world only.
name: stack_cube
agents:
  - {name: arm, base: [-0.615, 0.0, 0.0], reach: 0.85}
keypoints:
  red:   {object: cubeA}
  green: {object: cubeB}
subtasks: [move_red]
nodes:
  - {id: grasp_red, subtask: move_red, constraints: [{type: grasp, keypoint: red}]}
  - {id: place_red, subtask: move_red, constraints: [{type: above, keypoint: red, target: green, height: 0.04, tol: 0.004},
                                                     {type: release, keypoint: red}]}
edges:
  - {from: grasp_red, to: place_red, constraints: [{type: hold, keypoint: red}]}
