# ManiSkill's own PickCube-v1 (one Panda), driven from a task graph: the red cube (`cube`,
# 4 cm) is grasped and carried to the goal (`goal_site`, a green sphere the env hides from
# its cameras) in the air, and held there. Success is the env's evaluate(): the cube's
# centre within 2.5 cm of the goal and the arm static (joint speeds under 0.2).
#   goc run env=maniskill env.id=PickCube-v1 env.max_episode_steps=150 task=pick_cube
# The graph ends with the cube held: the final node has no `release`, so the arm's gripper
# stays closed once the graph is done and the arm holds still.
# No `scene`: the env builds its own, so this task runs in the ManiSkill world only.
name: pick_cube
agents:
  - {name: arm, base: [-0.615, 0.0, 0.0], reach: 0.85}
keypoints:
  cube: {object: cube}
  goal: {object: goal_site}
subtasks: [move_cube]
nodes:
  - {id: grasp_cube, subtask: move_cube, constraints: [{type: grasp, keypoint: cube}]}
  - {id: hold_at_goal, subtask: move_cube, constraints: [{type: at, keypoint: cube, target: goal, tol: 0.01}]}
edges:
  - {from: grasp_cube, to: hold_at_goal, constraints: [{type: hold, keypoint: cube}]}
goal:
  - {type: at, keypoint: cube, target: goal, tol: 0.02}
