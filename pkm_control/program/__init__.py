"""Part programs: the G-code interpreter, text -> Program (plain numpy and numba, no ROS).

:func:`interpret` reads the G-code that CAM posts write (README, "Part
programs") into a :class:`Program` the controller certifies and runs: the
controlled point's polyline in {w} with per-segment feed, rapid flag and
file line, per-vertex blend tolerance, and the events (dwell, pauses, tool
change, spindle, coolant, end) at their vertices.
"""

from pkm_control.program.codes import ProgramCode, ProgramError
from pkm_control.program.interpreter import (DEFAULT_CHORD_TOLERANCE, INCH, MILLIMETRE,
                                             interpret)
from pkm_control.program.model import EventKind, ModalState, Program

__all__ = ['ProgramCode', 'ProgramError', 'EventKind', 'ModalState', 'Program', 'interpret',
           'MILLIMETRE', 'INCH', 'DEFAULT_CHORD_TOLERANCE']
