# Default-goal fixture (tests/test_default_goal.py): an object released twice, first at a
# waypoint of the task, then at its final place; the goal is the final place only.
name: relay
agents:
  - {name: left,  base: [0.0, -0.6, 0.0], reach: 0.85}
  - {name: right, base: [0.0,  0.6, 0.0], reach: 0.85}
scene:
  objects:
    parcel: {kind: cube, size: 0.04, position: [0.10, -0.40, 0.02]}
keypoints:
  parcel: {object: parcel}
  mid:    {position: [0.10, 0.0, 0.02]}
  goal:   {position: [0.10, 0.40, 0.02]}
subtasks: [to_mid, to_goal]
nodes:
  - {id: grasp_1, subtask: to_mid,  constraints: [{type: grasp, keypoint: parcel}]}
  - {id: drop_mid, subtask: to_mid, constraints: [{type: at, keypoint: parcel, target: mid, tol: 0.01},
                                                  {type: release, keypoint: parcel}]}
  - {id: grasp_2, subtask: to_goal, constraints: [{type: grasp, keypoint: parcel}]}
  - {id: drop_goal, subtask: to_goal, constraints: [{type: at, keypoint: parcel, target: goal, tol: 0.01},
                                                    {type: release, keypoint: parcel}]}
edges:
  - {from: grasp_1, to: drop_mid, constraints: [{type: hold, keypoint: parcel}]}
  - {from: drop_mid, to: grasp_2}
  - {from: grasp_2, to: drop_goal, constraints: [{type: hold, keypoint: parcel}]}
