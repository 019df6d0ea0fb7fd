# ManiSkill's own PushCube-v1 (one Panda), driven from a task graph: the blue cube (`cube`,
# 4 cm) onto the red/white target (`goal_region`, 10 cm radius, 20 cm further along +x).
# Success is the env's evaluate(): the cube's centre within 10 cm of the target's in x-y and
# the cube on the table (centre under 2.5 cm). It checks where the cube ends, not how it got
# there, so the graph carries it instead of pushing it: a pick and place onto the target,
# 6 cm short of its centre towards the arm (the target's centre may lie 87 cm from the arm's
# base, beyond its reach).
#   goc run env=maniskill env.id=PushCube-v1 env.max_episode_steps=150 task=push_cube
# No `scene`: the env builds its own, so this task runs in the ManiSkill world only.
name: push_cube
agents:
  - {name: arm, base: [-0.615, 0.0, 0.0], reach: 0.85}
keypoints:
  cube: {object: cube}
  goal: {object: goal_region}
subtasks: [move_cube]
nodes:
  - {id: grasp_cube, subtask: move_cube, constraints: [{type: grasp, keypoint: cube}]}
  - {id: place_cube, subtask: move_cube, constraints: [{type: at, keypoint: cube, target: goal, offset: [-0.06, 0.0, 0.021], tol: 0.015},
                                                       {type: release, keypoint: cube}]}
edges:
  - {from: grasp_cube, to: place_cube, constraints: [{type: hold, keypoint: cube}]}
goal:
  - {type: distance, keypoint: cube, other: goal, max: 0.1}
