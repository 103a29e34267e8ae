"""Dimension synthesis and workspace analysis of the 2-PRR family (paper section 3.2).

Plain numpy, no ROS.  Lengths in m (any consistent unit works), angles in
rad, points in the base frame {b} of :mod:`pkm_control.kinematics`.  For
rail angles (alpha1, alpha2), modes and velocity amplification bounds
lambda_min < lambda < lambda_max, at strut length L:

1. ``L0`` puts a lambda bound exactly at rho = (0, 0) (:mod:`.synthesis`).
2. ``Drho`` is the largest joint range whose whole box [0, Drho]^2 keeps
   both bounds (:mod:`.synthesis`, on the bounds of :mod:`.bounds`).
3. The Cartesian workspace is the image of the box under the direct
   kinematics, free of singularities when the bounds hold
   (:mod:`.workspace`).
4. The largest rectangle inscribed in it, at a given or the best
   orientation, or the largest square (:mod:`.rectangles`, exact).
5. The envelope: bounding box of A, B, the rails and the workspace
   (:mod:`.workspace`).
6. Every length scaled so that the rectangle has a target area
   (:mod:`.sizing`; paper Table 2 scales to 1 m^2).

:mod:`.sweeps` searches the rail angles for the most compact design;
:mod:`.presets` holds the paper's three specifications.  The package
depends on :mod:`pkm_control.kinematics` only; :mod:`pkm_control.machine`
builds on it.  The command line (:mod:`.cli`, ``pkm-design``) and the
pictures (:mod:`.plots`, needs matplotlib) are not imported here.
"""

from pkm_control.design.bounds import (DesignError, amplification_at_joints, bound_violation,
                                       box_keeps_bounds)
from pkm_control.design.presets import PRESETS, preset_design
from pkm_control.design.rectangles import (Rectangle, Verification, largest_rectangle,
                                           largest_square, verify_rectangle, work_area)
from pkm_control.design.sizing import DesignResult, design_for_area
from pkm_control.design.sweeps import (SweepPoint, refine_sweep_point, sweep_grid,
                                       sweep_symmetric)
from pkm_control.design.synthesis import (Binding, Synthesis, base_length_candidates,
                                          feasible_joint_range, synthesize)
from pkm_control.design.workspace import (Envelope, envelope, isotropic_point,
                                          singularity_margins, workspace_boundary)

__all__ = [
    'DesignError', 'Binding', 'Rectangle', 'Envelope', 'Synthesis', 'DesignResult',
    'Verification', 'SweepPoint', 'PRESETS',
    'amplification_at_joints', 'bound_violation', 'base_length_candidates',
    'feasible_joint_range', 'synthesize', 'workspace_boundary', 'singularity_margins',
    'box_keeps_bounds', 'isotropic_point', 'largest_rectangle', 'largest_square', 'envelope',
    'verify_rectangle', 'work_area', 'design_for_area', 'sweep_symmetric', 'sweep_grid',
    'refine_sweep_point', 'preset_design',
]
