# What every machine of the family shares: limits to start from, the guard's
# bounds, the follower's and the simulated drives' tuning. Nodes load this
# file first, then one machine file (config/<architecture>.yaml, or your own),
# which names the architecture and overrides what differs:
#   ik_node --ros-args --params-file config/common.yaml --params-file config/orthoglide.yaml
# Shared parameters under /**, node-specific ones under /**/<node name>, which
# matches the node in any namespace (a plain `ik_node:` section applies only
# to /ik_node, and silently not to /cell1/ik_node). A later file overrides a
# node's entry only in that node's section.
/**:
  ros__parameters:
    # The two sliders, then the Z slide (a serial axis: its position is the
    # tool z in the workpiece frame). A machine without Z names two joints and
    # gives every per-joint array two entries (config/orthoglide_2axis.yaml).
    joint_names: [rho1, rho2, z]
    z_range: [-0.1, 0.1]         # m, stroke [z_min, z_max] of the Z slide
    # Per-joint limits (slider 1, slider 2, Z slide) shared by the IK node
    # (feed limiting) and the trajectory node (Ruckig); m/s, m/s^2, m/s^3.
    max_joint_velocity: [0.5, 0.5, 0.25]
    max_joint_acceleration: [2.0, 2.0, 2.0]
    max_joint_jerk: [20.0, 20.0, 20.0]

/**/ik_node:
  ros__parameters:
    # The guard (pkm_control/planning/). The paper's design puts lambda on its
    # bounds inside the work area (corners; for biglide2 the whole line
    # rho1 = rho2 has lambda1 = 3), and the guard must certify the bounds
    # between samples and within chord_tolerance of the path, so the start
    # values leave 0.1 % headroom over the design's 1/3 and 3.
    lambda_min: 0.333
    lambda_max: 3.003
    parallel_margin: 0.1         # |sin| of the strut angle; the design keeps >= 0.38
    serial_margin: 0.1           # |cos| of a strut to its rail; the design keeps >= 0.42
    sample_spacing: 0.001        # m, check samples along every segment
    chord_tolerance: 1.0e-6      # m, setpoint interpolation vs the planned path
    feed_rate: 0.05              # m/s (3 m/min); pkm-send sets it per path
    max_tool_acceleration: 0.5   # m/s^2, along the path
    max_tool_jerk: 5.0           # m/s^3, along the path
    blend_tolerance: 2.0e-5      # m: corners blended within 20 um (like G64 P0.02); 0 = exact stops
    blend_max_angle: 1.0472      # rad (60 deg): corners turning more still stop exactly
    workpiece_frame: workpiece
    base_frame: pkm_base
    feedback_timeout: 1.0        # s: older joint_states are no position
    start_tolerance: 1.0e-5      # m: a start this close outside is snapped in

/**/trajectory_node:
  ros__parameters:
    # Jerk-limited slider commands (pkm_control/runtime/); the limits
    # are the shared max_joint_* above.  Floats written as floats.
    control_rate: 500.0          # joint_commands (Hz); holds 1000.0 too
    status_rate: 10.0            # periodic trajectory_status (Hz)
    feed_override: 1.0           # playback time scale in [0, 1.5]; settable at run time
    feedback_timeout: 0.5        # s without fresh joint_states -> fault stop (a Python
                                 # process on a loaded 2-core VM stalls up to ~0.33 s)
    max_following_error: 0.01    # m, |measured - commanded| per slider -> fault stop
    joint_range_tolerance: 0.0001  # m a command may pass an end of [0, Drho]

/**/sim_axes_node:
  ros__parameters:
    # Simulated slider drives (pkm_control/runtime/). Floats written as
    # floats: a typed double array refuses [1, 1].
    rate: 500.0                  # joint_states (Hz): the control rate; 1 kHz (the
                                 # default) costs each subscriber ~20 % of a core in Python
    status_rate: 10.0            # periodic sim_axes_status (Hz)
    drive_model: second_order    # second_order | first_order | ideal
    bandwidth: 125.0             # rad/s: w_n (second order) or 1/tau (first order), 20 Hz
    damping: 0.8                 # zeta of the second-order position loop
    velocity_feedforward: 1.0    # fraction of the commanded velocity fed forward
    # Drive saturation, well above the planning limits in /** so that
    # planned motion stays clear of it.
    drive_max_velocity: [1.0, 1.0]          # m/s
    drive_max_acceleration: [20.0, 20.0]    # m/s^2
    encoder_resolution: 1.0e-7   # m (0.1 um linear scale)
    noise_stddev: 0.0            # m, Gaussian, seeded by random_seed
    random_seed: 0
    integration_step: 0.0005     # s, fixed model step (<= 1 / rate)
    command_timeout: 0.1         # s: older commands are stale, the drives hold
    command_extrapolation: 0.05  # s: between setpoints the drives move on at the commanded
                                 # velocity (cyclic synchronous interpolation), so that a
                                 # late trajectory_node cycle costs no following error
    # Not listed, so that -p can set them (a plain -p does not override an
    # entry of this node-specific section; -p sim_axes_node:NAME:=VALUE does, in
    # the root namespace):
    # start_position (m, default IK of the work area centre) and the faults
    # fault_frozen_feedback, fault_feedback_dropped, fault_stalled_joint,
    # fault_feedback_delay (s), fault_drop_fraction, also settable at runtime.
