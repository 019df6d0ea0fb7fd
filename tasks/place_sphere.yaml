# ManiSkill's own PlaceSphere-v1 (one Panda), driven from a task graph: the blue sphere
# (`sphere`, 2 cm radius) into the bin (`bin`, a kinematic tray whose 4 cm square inside is
# the sphere's width, walls 1 cm high). Success is the env's evaluate(): the sphere's centre
# within 5 mm of the bin's in x-y and 2.25 cm (within 5 mm) above it, i.e. resting on its
# floor, static and not grasped.
#   goc run env=maniskill env.id=PlaceSphere-v1 env.max_episode_steps=150 task=place_sphere
# No `scene`: the env builds its own, so this task runs in the ManiSkill world only.
name: place_sphere
agents:
  - {name: arm, base: [-0.615, 0.0, 0.0], reach: 0.85}
keypoints:
  sphere: {object: sphere}
  bin:    {object: bin}
subtasks: [move_sphere]
nodes:
  - {id: grasp_sphere, subtask: move_sphere, constraints: [{type: grasp, keypoint: sphere}]}
  - {id: place_sphere, subtask: move_sphere, constraints: [{type: at, keypoint: sphere, target: bin, offset: [0.0, 0.0, 0.025], tol: 0.003},
                                                           {type: release, keypoint: sphere}]}
edges:
  - {from: grasp_sphere, to: place_sphere, constraints: [{type: hold, keypoint: sphere}]}
goal:
  - {type: at, keypoint: sphere, target: bin, offset: [0.0, 0.0, 0.0225], tol: 0.005}
