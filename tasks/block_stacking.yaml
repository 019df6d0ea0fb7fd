# Three-block stacking (paper Sec. IV, Table I): parallel pickups, sequenced placements.
# Two agents across the table; any agent may move any block (the assignment decides).
# Blue lies 25 cm from the goal: closer, grasping it while the other arm places green put
# two Panda hands within reach of each other over the tower (ManiSkill).
name: block_stacking
agents:
  - {name: left,  base: [0.0, -0.6, 0.0], reach: 0.85}
  - {name: right, base: [0.0,  0.6, 0.0], reach: 0.85}
scene:
  objects:
    red:   {kind: cube, size: 0.04, position: [0.10, -0.25, 0.02], jitter: 0.03}
    green: {kind: cube, size: 0.04, position: [0.10,  0.25, 0.02], jitter: 0.03}
    blue:  {kind: cube, size: 0.04, position: [-0.25, 0.00, 0.02], jitter: 0.03}
keypoints:
  red:   {object: red}
  green: {object: green}
  blue:  {object: blue}
  goal:  {position: [0.0, 0.0, 0.02]}
subtasks: [move_red, move_green, move_blue]
nodes:
  - {id: grasp_red,   subtask: move_red,   constraints: [{type: grasp, keypoint: red}]}
  - {id: place_red,   subtask: move_red,   constraints: [{type: at, keypoint: red, target: goal, tol: 0.01},
                                                         {type: release, keypoint: red}]}
  - {id: grasp_green, subtask: move_green, constraints: [{type: grasp, keypoint: green}]}
  - {id: place_green, subtask: move_green, constraints: [{type: above, keypoint: green, target: red, height: 0.04, tol: 0.01},
                                                         {type: release, keypoint: green}]}
  - {id: grasp_blue,  subtask: move_blue,  constraints: [{type: grasp, keypoint: blue}]}
  - {id: place_blue,  subtask: move_blue,  constraints: [{type: above, keypoint: blue, target: green, height: 0.04, tol: 0.01},
                                                         {type: release, keypoint: blue}]}
edges:
  - {from: grasp_red,   to: place_red,   constraints: [{type: hold, keypoint: red}]}
  - {from: grasp_green, to: place_green, constraints: [{type: hold, keypoint: green}]}
  - {from: grasp_blue,  to: place_blue,  constraints: [{type: hold, keypoint: blue}]}
  - {from: place_red,   to: place_green}
  - {from: place_green, to: place_blue}
