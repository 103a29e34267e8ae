# orthoglide_2axis: the paper's orthoglide without the Z slide (the planar
# machine of the paper itself). Loaded after config/common.yaml, like any
# machine file: two joint names, and every per-joint array with two entries
# (the sliders'). Motions that move Z are refused (Z_NOT_AVAILABLE); tool
# points have z = 0.
/**:
  ros__parameters:
    architecture: orthoglide
    joint_names: [rho1, rho2]
    max_joint_velocity: [0.5, 0.5]
    max_joint_acceleration: [2.0, 2.0]
    max_joint_jerk: [20.0, 20.0]
