# Footstep plans written in lipm_walking_controller's configuration format (its
# etc/LIPMWalking.in.yaml layout: `plans.<robot>.<name>`, contacts as `pose` + `surface`), to show
# and test that such files are read as they are: `plan = "LIPMWalking.yaml#hrp4/walk_forward_1m"`
# in a scenario, or `stack plan convert plans/lipm/LIPMWalking.yaml#hrp4/walk_forward_1m`.
# The plans are this project's; HRP-4 stands at y = +-0.09 in that controller's plans.

# Default MPC weights of every plan without its own (jerk, CoM velocity error x and y, ZMP error).
mpc:
  weights:
    jerk: 1.0
    vel: [10.0, 100.0]
    zmp: 1000.0

robot_models:
  hrp4:
    # HRP-4's sole as that controller's configuration states it; this project ignores it in
    # favour of the robot model's soles, and says so in a warning.
    sole:
      half_length: 0.112
      half_width: 0.065
      friction: 0.7

plans:
  hrp4:
    # 1 m forward in 0.2 m steps, right foot first, with a CoM velocity reference per step.
    walk_forward_1m:
      double_support_duration: 0.2
      single_support_duration: 0.8
      swing_height: 0.04
      contacts:
        - pose:
            translation: [0.0, -0.09, 0.0]
          surface: RightFootCenter
        - pose:
            translation: [0.0, 0.09, 0.0]
          surface: LeftFootCenter
        - pose:
            translation: [0.2, -0.09, 0.0]
          ref_vel: [0.1, 0.0, 0.0]
          surface: RightFootCenter
        - pose:
            translation: [0.4, 0.09, 0.0]
          ref_vel: [0.2, 0.0, 0.0]
          surface: LeftFootCenter
        - pose:
            translation: [0.6, -0.09, 0.0]
          ref_vel: [0.2, 0.0, 0.0]
          surface: RightFootCenter
        - pose:
            translation: [0.8, 0.09, 0.0]
          ref_vel: [0.1, 0.0, 0.0]
          surface: LeftFootCenter
        - pose:
            translation: [1.0, -0.09, 0.0]
          surface: RightFootCenter
        - pose:
            translation: [1.0, 0.09, 0.0]
          surface: LeftFootCenter
    # A turned walk: three steps along a heading of 0.2 rad, the soles given by rotation matrices
    # (SpaceVecAlg's convention, the transpose of the sole-to-world rotation).
    turned_steps:
      double_support_duration: 0.2
      single_support_duration: 0.8
      swing_height: 0.04
      contacts:
        - pose:
            translation: [0.0, 0.09, 0.0]
          surface: LeftFootCenter
        - pose:
            translation: [0.0, -0.09, 0.0]
          surface: RightFootCenter
        - pose:
            translation: [0.179, 0.124, 0.0]
            rotation: [0.980067, 0.198669, 0.0, -0.198669, 0.980067, 0.0, 0.0, 0.0, 1.0]
          surface: LeftFootCenter
        - pose:
            translation: [0.232, -0.042, 0.0]
            rotation: [0.980067, 0.198669, 0.0, -0.198669, 0.980067, 0.0, 0.0, 0.0, 1.0]
          surface: RightFootCenter
        - pose:
            translation: [0.232, 0.135, 0.0]
            rotation: [0.980067, 0.198669, 0.0, -0.198669, 0.980067, 0.0, 0.0, 0.0, 1.0]
          surface: LeftFootCenter
    # Generated from its step length: 1 m forward (the file gives no distance; a warning says so).
    custom_forward:
      double_support_duration: 0.2
      single_support_duration: 0.8
      step_length: 0.2
      swing_height: 0.04
      contacts:
        - pose:
            translation: [0.0, -0.09, 0.0]
          surface: RightFootCenter
        - pose:
            translation: [0.0, 0.09, 0.0]
          surface: LeftFootCenter
