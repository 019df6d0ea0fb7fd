# The built-in kinematic world (plugin goc-kinematic).
name: kinematic
control_dt: 0.05
v_max: [0.6, 0.6, 0.6, 2.0]
a_max: [3.0, 3.0, 3.0, 10.0]
grasp_radius: 0.025
