# Move one body nobody has touched yet to a random spot (drawn from the episode seed) in
# `region` [[x_min, y_min], [x_max, y_max]] [m], at least `min_shift` from where it was,
# `clearance` clear of other bodies and fixed keypoints, and in some agent's reach.
kind: relocate
after_node: grasp
delay: 1.0
params:
  region: [[-0.3, -0.3], [0.2, 0.3]]
  min_shift: 0.2
  clearance: 0.1
