# Move an object (params.object, params.position or params.delta) at a given time.
kind: move_object
at_time: 1.0
params:
  object: blue
  delta: [0.05, 0.05, 0.0]
