# Knock the held object out of the gripper `delay` s after the first grasp completes.
kind: knock_out
after_node: grasp
delay: 0.5
params: {}
