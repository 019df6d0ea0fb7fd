# @package _global_
# env=ros2: the planner drives a ROS 2 cell live over DDS (a real cell, or `goc robot-sim`):
# it reads the cell's cameras, /tf, /tf_static and /joint_states as a replay reads a bag and
# answers every observation with per-arm commands (goc_ros2/world.py's docstring has the rules).
env:
  name: ros2
  domain_id: 0            # the DDS domain (ROS_DOMAIN_ID), 0..232
  loopback: false         # true: this machine only (loopback interface, unicast discovery)
  profile: realsense      # sensor topic layout: realsense (/camera/<camera>/color/image_raw, ...)
                          #   or goc (/<camera>/color/image_raw, ...); topics below override it
  topics: null            # topic names over the profile's: sensor keys (color, depth, camera_info,
                          #   segmentation, joint_states, tf, tf_static, keypoints, world_frame,
                          #   tool_frame, ...), command keys (twist, pose, gripper: templates in
                          #   {agent}; graph, plan) and clock (goc_ros2/topics.py)
  cameras: null           # null: every camera publishing on the colour template by the first
                          #   observation (as the perception source needs frames: goc run makes
                          #   it true or false); or a list of names; false: none
  arm: null               # how every agent's arm is read (as replay.arm), e.g.
                          #   {urdf: panda, prefix: '{agent}_'}: /joint_states through the URDF;
                          #   null: the project's own {agent}/x.. joints or {agent}/tool frames
  arms: null              # per agent, over arm: {left: {prefix: l_}, ...}
  command: twist          # twist (MoveIt Servo TwistStamped), pose (PoseStamped) or both;
                          #   the gripper (std_msgs/Bool) always
  control_dt: 0.05        # [s] the cell's frame period
  frame_timeout: 1.0      # [s] the watchdog: no fresh observation this long -> stop every arm, end
  settle_time: 1.0        # [s of the cell's time] the planner done: arms held still this long (or
                          #   until the cell's verdict says success) while the cell finishes
  startup_timeout: 30.0   # [s] the longest wait for the first complete observation
  slop: 0.015             # [s] largest header-stamp difference of a colour and a depth frame that
                          #   pair; also how far past their samples joint states and tf are read
  sim_time: auto          # auto: follow /clock when the cell publishes it; true; false
  objects: null           # name -> {id, half}: segmentation ids and half extents [m]
  margins: null           # the cell's planner margins [m], e.g. ManiSkill's {min_distance: 0.1,
                          #   clearance: 0.25, approach_height: 0.06, grasp_settle: inf,
                          #   plan_tol_scale: 0.2}; null: the planner's own
  record: null            # a rosbag2 directory to record the session into (replayable with
                          #   perception=replay replay.path=<dir>)
  goal_tol: null          # [m] the goal's tolerance on a simulated cell's true keypoints (null: 0)
  tool_rotations: null    # whether observations give the tools' orientations (null: with arm/arms)

max_time: 600.0           # [s] of the cell's time
