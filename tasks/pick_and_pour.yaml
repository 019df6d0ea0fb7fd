# Pick-and-pour (paper Sec. IV, Table II), kinematic version: two agents each pick up a cup,
# meet at the pouring spot at the same instant (a synchronised node), the pouring cup tilts
# over the container, comes back upright, and both cups are put down apart from each other.
# The kinematic world has no liquid: success is the final placement; the pour itself is the
# `meet` node's constraints (cup above the container, tilted), checked when it progresses.
name: pick_and_pour
agents:
  - {name: left,  base: [0.0, -0.6, 0.0], reach: 0.85}
  - {name: right, base: [0.0,  0.6, 0.0], reach: 0.85}
scene:
  objects:
    cup:       {kind: cup, size: [0.06, 0.06, 0.10], position: [0.15, -0.30, 0.05], jitter: 0.03}
    container: {kind: cup, size: [0.08, 0.08, 0.10], position: [0.15,  0.30, 0.05], jitter: 0.03}
keypoints:
  cup:            {object: cup}
  container:      {object: container}
  pour_spot:      {position: [0.0, 0.0, 0.15]}
  cup_down:       {position: [-0.15, -0.25, 0.05]}
  container_down: {position: [-0.15,  0.25, 0.05]}
subtasks: [pour_cup, hold_container]
nodes:
  - {id: grasp_cup,       subtask: pour_cup,       constraints: [{type: grasp, keypoint: cup}]}
  - {id: grasp_container, subtask: hold_container, constraints: [{type: grasp, keypoint: container}]}
  - id: pour
    subtasks: [pour_cup, hold_container]
    constraints:
      - {type: at, keypoint: container, target: pour_spot, tol: 0.02}
      - {type: above, keypoint: cup, target: container, height: 0.12, tol: 0.01}
      - {type: tilt, keypoint: cup, min: 1.2, actor: pour_cup}
  - {id: upright,         subtask: pour_cup,       constraints: [{type: tilt, keypoint: cup, max: 0.1},
                                                                 {type: height, keypoint: cup, min: 0.2}]}
  - {id: put_cup,         subtask: pour_cup,       constraints: [{type: at, keypoint: cup, target: cup_down, tol: 0.01},
                                                                 {type: release, keypoint: cup}]}
  - {id: put_container,   subtask: hold_container, constraints: [{type: at, keypoint: container, target: container_down, tol: 0.01},
                                                                 {type: release, keypoint: container}]}
edges:
  - {from: grasp_cup,       to: pour,          constraints: [{type: hold, keypoint: cup}]}
  - {from: grasp_container, to: pour,          constraints: [{type: hold, keypoint: container}]}
  - {from: pour,            to: upright,       constraints: [{type: hold, keypoint: cup}]}
  - {from: upright,         to: put_cup,       constraints: [{type: hold, keypoint: cup}]}
  - {from: pour,            to: put_container, constraints: [{type: hold, keypoint: container}]}
