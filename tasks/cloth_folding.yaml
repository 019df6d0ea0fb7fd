# Cloth folding (paper Sec. IV, the real-world task), kinematic version: two agents fold a
# 30 cm square cloth lengthwise twice. Fold 1: each agent takes a corner of the far (+x) edge,
# lifts it over the middle and lays it onto the near (-x) corner on its side (1 cm inside it:
# the crease takes some cloth). Fold 2: each
# agent pinches the stacked corners of the -x edge and lays them at the first fold's crease
# (x = 0): a strip a quarter of the cloth wide, four layers thick. Each fold ends at a
# synchronised node of both subtasks (E=): the two corners land and are let go together.
# Success: the cloth's true corners lie where the folds put them, at rest, nothing held.
name: cloth_folding
agents:
  - {name: left,  base: [0.0, -0.6, 0.0], reach: 0.85}
  - {name: right, base: [0.0,  0.6, 0.0], reach: 0.85}
scene:
  objects:
    cloth: {kind: cloth, size: 0.3, resolution: 9, position: [0.0, 0.0], jitter: 0.015}
keypoints:
  far_left:   {object: cloth, corner: [1, -1]}
  far_right:  {object: cloth, corner: [1, 1]}
  near_left:  {object: cloth, corner: [-1, -1]}
  near_right: {object: cloth, corner: [-1, 1]}
  lift1_left:  {position: [0.0, -0.15, 0.13]}
  lift1_right: {position: [0.0,  0.15, 0.13]}
  lift2_left:  {position: [-0.075, -0.15, 0.07]}
  lift2_right: {position: [-0.075,  0.15, 0.07]}
  crease_left:  {position: [0.0, -0.15, 0.004]}
  crease_right: {position: [0.0,  0.15, 0.004]}
subtasks: [fold_left, fold_right]
nodes:
  - {id: grasp_far_left,   subtask: fold_left,  constraints: [{type: grasp, keypoint: far_left}]}
  - {id: grasp_far_right,  subtask: fold_right, constraints: [{type: grasp, keypoint: far_right}]}
  - {id: lift1_left,  subtask: fold_left,  constraints: [{type: at, keypoint: far_left,  target: lift1_left,  tol: 0.03}]}
  - {id: lift1_right, subtask: fold_right, constraints: [{type: at, keypoint: far_right, target: lift1_right, tol: 0.03}]}
  - id: fold1
    subtasks: [fold_left, fold_right]
    constraints:
      - {type: at, keypoint: far_left,  target: near_left,  offset: [0.01, 0.0, 0.004], tol: 0.02}
      - {type: at, keypoint: far_right, target: near_right, offset: [0.01, 0.0, 0.004], tol: 0.02}
      - {type: release, keypoint: far_left,  actor: fold_left}
      - {type: release, keypoint: far_right, actor: fold_right}
  - {id: grasp_near_left,  subtask: fold_left,  constraints: [{type: grasp, keypoint: near_left}]}
  - {id: grasp_near_right, subtask: fold_right, constraints: [{type: grasp, keypoint: near_right}]}
  - {id: lift2_left,  subtask: fold_left,  constraints: [{type: at, keypoint: near_left,  target: lift2_left,  tol: 0.03}]}
  - {id: lift2_right, subtask: fold_right, constraints: [{type: at, keypoint: near_right, target: lift2_right, tol: 0.03}]}
  - id: fold2
    subtasks: [fold_left, fold_right]
    constraints:
      - {type: at, keypoint: near_left,  target: crease_left,  tol: 0.02}
      - {type: at, keypoint: near_right, target: crease_right, tol: 0.02}
      - {type: release, keypoint: near_left,  actor: fold_left}
      - {type: release, keypoint: near_right, actor: fold_right}
edges:
  - {from: grasp_far_left,   to: lift1_left,  constraints: [{type: hold, keypoint: far_left}]}
  - {from: lift1_left,       to: fold1,       constraints: [{type: hold, keypoint: far_left}]}
  - {from: grasp_far_right,  to: lift1_right, constraints: [{type: hold, keypoint: far_right}]}
  - {from: lift1_right,      to: fold1,       constraints: [{type: hold, keypoint: far_right}]}
  - {from: fold1,            to: grasp_near_left}
  - {from: fold1,            to: grasp_near_right}
  - {from: grasp_near_left,  to: lift2_left,  constraints: [{type: hold, keypoint: near_left}]}
  - {from: lift2_left,       to: fold2,       constraints: [{type: hold, keypoint: near_left}]}
  - {from: grasp_near_right, to: lift2_right, constraints: [{type: hold, keypoint: near_right}]}
  - {from: lift2_right,      to: fold2,       constraints: [{type: hold, keypoint: near_right}]}
goal:
  - {type: at, keypoint: near_left,  target: crease_left,  tol: 0.025}
  - {type: at, keypoint: near_right, target: crease_right, tol: 0.025}
  - {type: at, keypoint: far_left,   target: crease_left,  tol: 0.025}
  - {type: at, keypoint: far_right,  target: crease_right, tol: 0.025}
