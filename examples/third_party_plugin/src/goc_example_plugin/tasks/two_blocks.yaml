# Two blocks, two agents: each picks one, the yellow one goes on the purple one.
name: two_blocks
agents:
  - {name: west, base: [-0.6, 0.0, 0.0], reach: 0.9}
  - {name: east, base: [ 0.6, 0.0, 0.0], reach: 0.9}
scene:
  objects:
    purple: {kind: cube, size: 0.04, position: [-0.25, 0.10, 0.02], jitter: 0.02}
    yellow: {kind: cube, size: 0.04, position: [ 0.25, 0.10, 0.02], jitter: 0.02}
keypoints:
  purple: {object: purple}
  yellow: {object: yellow}
  goal:   {position: [0.0, -0.1, 0.02]}
subtasks: [move_purple, move_yellow]
nodes:
  - {id: grasp_purple, subtask: move_purple, constraints: [{type: grasp, keypoint: purple}]}
  - {id: place_purple, subtask: move_purple, constraints: [{type: at, keypoint: purple, target: goal},
                                                           {type: release, keypoint: purple}]}
  - {id: grasp_yellow, subtask: move_yellow, constraints: [{type: grasp, keypoint: yellow}]}
  - {id: place_yellow, subtask: move_yellow, constraints: [{type: above, keypoint: yellow, target: purple, height: 0.04},
                                                           {type: release, keypoint: yellow}]}
edges:
  - {from: grasp_purple, to: place_purple, constraints: [{type: hold, keypoint: purple}]}
  - {from: grasp_yellow, to: place_yellow, constraints: [{type: hold, keypoint: yellow}]}
  - {from: place_purple, to: place_yellow}
