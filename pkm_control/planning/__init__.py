"""Planning: the guard that admits a motion as a whole, checks it and times it (no ROS).

Other layers import from here:

- :class:`Guard` (guard.py): the coordinator, ``plan``, ``plan_target``,
  ``plan_path``, ``check_work_area``, ``tool_state``;
- :class:`GuardConfig` and its parameter table :data:`GUARD_PARAMETERS`
  (config.py);
- :class:`Verdict` and :class:`JointSamples` (verdict.py), with the codes
  :class:`GuardCode` (codes.py) and ``outcome.CommonCode``;
- :func:`resolve_frame` (checks.py) and :class:`ToolState` (measures.py).

The jobs behind the Guard: checks.py (input), blending.py (the executed
path), certify.py and offences.py (sampling, certification, the reasons),
profiles.py (zones, Ruckig profiles), timing.py (joint rates, time
scaling), setpoints.py (setpoint placement and refinement).
"""

from pkm_control.planning.checks import resolve_frame
from pkm_control.planning.codes import GuardCode
from pkm_control.planning.config import BLEND_MAX_ANGLE_LIMIT, GUARD_PARAMETERS, GuardConfig
from pkm_control.planning.guard import Guard
from pkm_control.planning.measures import ToolState
from pkm_control.planning.verdict import JointSamples, Verdict

__all__ = ['Guard', 'GuardConfig', 'GUARD_PARAMETERS', 'BLEND_MAX_ANGLE_LIMIT', 'GuardCode',
           'Verdict', 'JointSamples', 'resolve_frame', 'ToolState']
