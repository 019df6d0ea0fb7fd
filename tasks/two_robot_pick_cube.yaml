# ManiSkill's own TwoRobotPickCube-v1, driven from a task graph: the left arm carries the red
# cube (`cube`, 4 cm, which the env lays within the left arm's reach only) to a hand-over
# spot midway between the arms, and the right arm takes it from there to the goal
# (`goal_site`, a green sphere the env hides from its cameras, up to 30 cm above the table
# on the right arm's side) and holds it there. Success is the env's evaluate(): the cube's
# centre within 2.5 cm of the goal and the right arm static (joint speeds under 0.2).
#   goc run env=maniskill env.id=TwoRobotPickCube-v1 env.max_episode_steps=300 \
#     task=two_robot_pick_cube
# The graph ends with the cube held: the final node has no `release`, so the right arm's
# gripper stays closed once the graph is done and the arm holds still.
# No `scene`: the env builds its own, so this task runs in the ManiSkill world only.
name: two_robot_pick_cube
agents:
  - {name: left,  base: [0.0, -0.75, 0.0], reach: 0.85}
  - {name: right, base: [0.0,  0.75, 0.0], reach: 0.85}
keypoints:
  cube:     {object: cube}
  goal:     {object: goal_site}
  handover: {position: [0.0, 0.0, 0.02]}
nodes:
  - {id: grasp_left,  agent: left,  constraints: [{type: grasp, keypoint: cube}]}
  - {id: hand_over,   agent: left,  constraints: [{type: at, keypoint: cube, target: handover, offset: [0.0, 0.0, 0.001], tol: 0.01},
                                                  {type: release, keypoint: cube}]}
  - {id: grasp_right, agent: right, constraints: [{type: grasp, keypoint: cube}]}
  - {id: hold_at_goal, agent: right, constraints: [{type: at, keypoint: cube, target: goal, tol: 0.01}]}
edges:
  - {from: grasp_left,  to: hand_over,    constraints: [{type: hold, keypoint: cube}]}
  - {from: hand_over,   to: grasp_right}
  - {from: grasp_right, to: hold_at_goal, constraints: [{type: hold, keypoint: cube}]}
goal:
  - {type: at, keypoint: cube, target: goal, tol: 0.02}
