# Default-goal fixture (tests/test_default_goal.py): an object released twice, first at a
# waypoint of the task, then at its final place; the goal is the final place only.
name: swap
agents:
  - {name: left,  base: [0.0, -0.6, 0.0], reach: 0.85}
  - {name: right, base: [0.0,  0.6, 0.0], reach: 0.85}
scene:
  objects:
    red:  {kind: cube, size: 0.04, position: [0.10, -0.20, 0.02]}
    blue: {kind: cube, size: 0.04, position: [0.10,  0.20, 0.02]}
keypoints:
  red:    {object: red}
  blue:   {object: blue}
  spot_a: {position: [0.10, -0.20, 0.02]}
  spot_b: {position: [0.10,  0.20, 0.02]}
  buffer: {position: [-0.20, 0.0, 0.02]}
subtasks: [red_out, blue_over, red_in]
nodes:
  - {id: grasp_red_1, subtask: red_out, constraints: [{type: grasp, keypoint: red}]}
  - {id: red_to_buffer, subtask: red_out, constraints: [{type: at, keypoint: red, target: buffer, tol: 0.01},
                                                        {type: release, keypoint: red}]}
  - {id: grasp_blue, subtask: blue_over, constraints: [{type: grasp, keypoint: blue}]}
  - {id: blue_to_a, subtask: blue_over, constraints: [{type: at, keypoint: blue, target: spot_a, tol: 0.01},
                                                      {type: release, keypoint: blue}]}
  - {id: grasp_red_2, subtask: red_in, constraints: [{type: grasp, keypoint: red}]}
  - {id: red_to_b, subtask: red_in, constraints: [{type: at, keypoint: red, target: spot_b, tol: 0.01},
                                                  {type: release, keypoint: red}]}
edges:
  - {from: grasp_red_1, to: red_to_buffer, constraints: [{type: hold, keypoint: red}]}
  - {from: grasp_blue, to: blue_to_a, constraints: [{type: hold, keypoint: blue}]}
  - {from: red_to_buffer, to: blue_to_a}
  - {from: red_to_buffer, to: grasp_red_2}
  - {from: blue_to_a, to: red_to_b}
  - {from: grasp_red_2, to: red_to_b, constraints: [{type: hold, keypoint: red}]}
