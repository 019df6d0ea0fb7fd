# ManiSkill's own PullCube-v1 (one Panda), driven from a task graph: the blue cube (`cube`,
# 4 cm) onto the red/white target (`goal_region`, 10 cm radius, 20 cm nearer the arm, along -x).
# Success is the env's evaluate(): the cube's centre within 10 cm of the target's in x-y.
# It checks where the cube ends, not how it got there, so the graph carries it instead of
# pulling it: a pick and place onto the target's centre.
#   goc run env=maniskill env.id=PullCube-v1 env.max_episode_steps=150 task=pull_cube
# No `scene`: the env builds its own, so this task runs in the ManiSkill world only.
name: pull_cube
agents:
  - {name: arm, base: [-0.615, 0.0, 0.0], reach: 0.85}
keypoints:
  cube: {object: cube}
  goal: {object: goal_region}
subtasks: [move_cube]
nodes:
  - {id: grasp_cube, subtask: move_cube, constraints: [{type: grasp, keypoint: cube}]}
  - {id: place_cube, subtask: move_cube, constraints: [{type: at, keypoint: cube, target: goal, offset: [0.0, 0.0, 0.021], tol: 0.02},
                                                       {type: release, keypoint: cube}]}
edges:
  - {from: grasp_cube, to: place_cube, constraints: [{type: hold, keypoint: cube}]}
goal:
  - {type: distance, keypoint: cube, other: goal, max: 0.1}
