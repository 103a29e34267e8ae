"""The live view: the mechanism, its work area and its paths as plain data (no ROS).

:mod:`~pkm_control.tools.view.scene` builds the geometry from a
:class:`~pkm_control.machine.Machine` and joint positions;
:mod:`~pkm_control.tools.view.paths` keeps the admitted and the executed
path; :mod:`pkm_control.ros.view_node` turns both into
``visualization_msgs/MarkerArray`` messages.
"""

from pkm_control.tools.view.paths import AdmittedPath, Trail
from pkm_control.tools.view.scene import (Mechanism, amplification_badness, badness_colours,
                                          lambda_colours, mechanism, rail_segments, tool_path,
                                          z_slide,
                                          work_area_outline, workpiece_axes)

__all__ = ['Mechanism', 'mechanism', 'rail_segments', 'tool_path', 'z_slide', 'work_area_outline',
           'workpiece_axes', 'amplification_badness', 'badness_colours', 'lambda_colours',
           'AdmittedPath', 'Trail']
