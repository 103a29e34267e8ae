"""Simulated slider drives: the hardware stand-in that closes the loop (no ROS).

Two position-controlled linear axes (the sliders rho1, rho2), integrated
with their own fixed time step, whatever the rate at which commands
arrive.  Time is passed in explicitly, so everything here runs in plain
unit tests.  One module per job:

* :mod:`~pkm_control.runtime.drives.config`: the parameter table
  (:data:`DRIVE_PARAMETERS`), :class:`DriveConfig`, :class:`Faults`;
* :mod:`~pkm_control.runtime.drives.codes`: why a command is refused;
* :mod:`~pkm_control.runtime.drives.commands`: the command reference
  (clamp, hold or extrapolate, stale), matching a command by joint name;
* :mod:`~pkm_control.runtime.drives.model`: one slider's drive (second
  order, first order, ideal; saturation; end stops);
* :mod:`~pkm_control.runtime.drives.feedback`: the measured samples
  (quantisation, noise, frozen, dropped, delayed);
* :mod:`~pkm_control.runtime.drives.pacing`: when stamped commands take
  effect on the simulator's own clock;
* :mod:`~pkm_control.runtime.drives.homing`: the reference, searched at
  the home switch and set (drive-side homing);
* :mod:`~pkm_control.runtime.drives.sim_axes`: :class:`SimAxes`, the
  coordinator, and its status.
"""

from pkm_control.runtime.drives.codes import DriveCode
from pkm_control.runtime.drives.commands import CommandReference, match_joint_command
from pkm_control.runtime.drives.config import (DRIVE_PARAMETERS, END_STOP_TOLERANCE,
                                               FAULT_PARAMETERS, MAX_FEEDBACK_DELAY, MODELS,
                                               PARAMETERS, DriveConfig, DriveModel, Faults,
                                               HomingConfig, SimAxesError)
from pkm_control.runtime.drives.feedback import Feedback, FeedbackChannel
from pkm_control.runtime.drives.homing import Homing
from pkm_control.runtime.drives.model import SliderDrive
from pkm_control.runtime.drives.pacing import CommandPacer
from pkm_control.runtime.drives.sim_axes import SimAxes, Status, StatusLevel

__all__ = [
    'DriveCode', 'CommandReference', 'match_joint_command', 'DRIVE_PARAMETERS',
    'END_STOP_TOLERANCE', 'FAULT_PARAMETERS', 'MAX_FEEDBACK_DELAY', 'MODELS', 'PARAMETERS',
    'DriveConfig', 'DriveModel', 'Faults', 'HomingConfig', 'Homing', 'SimAxesError', 'Feedback',
    'FeedbackChannel',
    'SliderDrive', 'CommandPacer', 'SimAxes', 'Status', 'StatusLevel',
]
