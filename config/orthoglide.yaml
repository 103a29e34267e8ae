# orthoglide: the paper's machine (Wenger, Gosselin, Chablat), dimensioned by the
# section 3.2 synthesis for a 1 m^2 work area, with limits to start from.
# One file configures the whole machine: shared parameters under /**,
# node-specific ones under each node's name.
/**:
  ros__parameters:
    architecture: orthoglide
    joint_names: [rho1, rho2]
    # Per-slider limits shared by the IK node (feed limiting) and the
    # trajectory node (Ruckig); m/s, m/s^2, m/s^3.
    max_joint_velocity: [0.5, 0.5]
    max_joint_acceleration: [2.0, 2.0]
    max_joint_jerk: [20.0, 20.0]

ik_node:
  ros__parameters: {}

trajectory_node:
  ros__parameters: {}

sim_axes_node:
  ros__parameters: {}
