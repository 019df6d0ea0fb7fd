# Pick-and-pour (paper Sec. IV, Table II), for the kinematic and the ManiSkill world.
# `left` picks up the pouring cup (it holds the "liquid": small spheres in ManiSkill), `right`
# picks up the container by its handle, so that its hand stays off the opening. They meet at
# the pouring spot (a node both share): the container held just above the table there,
# and the cup waits upright above it. Then the cup tilts over the container and comes back
# upright while the container stays (`wait`, ordered after `upright`); both are put down apart.
# The kinematic world has no liquid: success is the final placement, and the pour itself is
# the shared nodes' constraints, checked when they progress. In ManiSkill success also needs
# most spheres in the container and none spilled (`scene.liquid`).
name: pick_and_pour
agents:
  - {name: left,  base: [0.0, -0.6, 0.0], reach: 0.85}
  - {name: right, base: [0.0,  0.6, 0.0], reach: 0.85}
scene:
  objects:
    cup:       {kind: cup, size: [0.06, 0.06, 0.07], position: [0.15, -0.30, 0.035], jitter: 0.03}
    container:
      kind: cup
      size: [0.12, 0.12, 0.08]
      position: [0.15, 0.15, 0.04]
      jitter: 0.03
      handle: {size: [0.14, 0.02, 0.03], side: +y}    # toward `right`
  liquid: {cup: cup, container: container, count: 16, radius: 0.006}
keypoints:
  cup:            {object: cup}
  container:      {object: container}
  handle:         {object: container, offset: [0.0, 0.13, 0.025]}   # the handle's centre
  pour_spot:      {position: [0.0, -0.15, 0.08]}     # the container's centre, held 4 cm above the table
  cup_down:       {position: [-0.15, -0.25, 0.035]}
  container_down: {position: [-0.15,  0.20, 0.04]}
subtasks: [pour_cup, hold_container]
nodes:
  - {id: grasp_cup,       subtask: pour_cup,       constraints: [{type: grasp, keypoint: cup}]}
  - {id: grasp_container, subtask: hold_container, constraints: [{type: grasp, keypoint: handle}]}
  - id: meet
    subtasks: [pour_cup, hold_container]
    constraints:
      - {type: at, keypoint: container, target: pour_spot, tol: 0.02}
      - {type: at, keypoint: cup, target: container, offset: [-0.02, 0.0, 0.13], tol: 0.01}
      - {type: tilt, keypoint: cup, min: -0.05, max: 0.05, tol: 0.1, actor: pour_cup}
      - {type: tilt, keypoint: container, min: -0.05, max: 0.05, tol: 0.1, actor: hold_container}
  - id: pour
    subtask: pour_cup
    constraints:
      - {type: at, keypoint: cup, target: container, offset: [-0.02, 0.0, 0.13], tol: 0.02}
      - {type: tilt, keypoint: cup, min: 2.1, tol: 0.2}
  - id: upright          # back upright over the container: what is left in the cup drips into it
    subtask: pour_cup
    constraints:
      - {type: at, keypoint: cup, target: container, offset: [-0.02, 0.0, 0.13], tol: 0.02}
      - {type: tilt, keypoint: cup, min: -0.05, max: 0.05, tol: 0.1}
  - id: wait             # the container stays at the pouring spot until the cup is upright
    subtask: hold_container
    constraints: [{type: at, keypoint: container, target: pour_spot, tol: 0.02},
                  {type: tilt, keypoint: container, min: -0.05, max: 0.05, tol: 0.1}]
  - {id: put_cup,         subtask: pour_cup,       constraints: [{type: at, keypoint: cup, target: cup_down, tol: 0.01},
                                                                 {type: release, keypoint: cup}]}
  - {id: put_container,   subtask: hold_container, constraints: [{type: at, keypoint: container, target: container_down, tol: 0.01},
                                                                 {type: release, keypoint: handle}]}
edges:
  - {from: grasp_cup,       to: meet,          constraints: [{type: hold, keypoint: cup}]}
  - {from: grasp_container, to: meet,          constraints: [{type: hold, keypoint: handle}, {type: hold, keypoint: container}]}
  - {from: meet,            to: pour,          constraints: [{type: hold, keypoint: cup}]}
  - {from: pour,            to: upright,       constraints: [{type: hold, keypoint: cup}]}
  - {from: upright,         to: put_cup,       constraints: [{type: hold, keypoint: cup}]}
  - {from: meet,            to: wait,          constraints: [{type: hold, keypoint: handle}, {type: hold, keypoint: container}]}
  - {from: upright,         to: wait}
  - {from: wait,            to: put_container, constraints: [{type: hold, keypoint: handle}, {type: hold, keypoint: container}]}
