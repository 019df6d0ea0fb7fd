# Paper Table III's disturbance setting, "objects pushed from robot hands or object
# locations altered": both, in every episode. 0.5 s after the first grasp a held block is
# knocked out of its gripper (it lands 15 cm aside); 1 s after it one block nobody has
# touched yet is put down at a random spot (see relocate.yaml).
kind: mix
items:
  - kind: knock_out
    after_node: grasp
    delay: 0.5
  - kind: relocate
    after_node: grasp
    delay: 1.0
    params:
      region: [[-0.3, -0.3], [0.2, 0.3]]
      min_shift: 0.2
      clearance: 0.1
