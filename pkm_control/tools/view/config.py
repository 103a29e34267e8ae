"""view_node's parameters, declared once, and its marker ids (no ROS)."""

from __future__ import annotations

from pkm_control.params import Kind, ParamSpec, spec_table

__all__ = ['VIEW_PARAMETERS', 'VIEW_TABLE', 'MarkerId']

VIEW_PARAMETERS = (
    ParamSpec('view_rate', Kind.FLOAT, 10.0, 'markers rate: the mechanism and the executed '
              'path are drawn from the latest joint_states at this rate', unit='Hz', low=0.1,
              high=100.0, runtime=False),
    ParamSpec('refresh_period', Kind.FLOAT, 1.0, 'every marker is sent again at least this '
              'often, for a viewer that joins late (rails, work area, admitted path)',
              unit='s', low=0.1, high=60.0, runtime=False),
    ParamSpec('trail_length', Kind.INT, 2000, 'most points of the executed path (the newest '
              'are kept)', low=2, high=100_000, runtime=False),
    ParamSpec('trail_spacing', Kind.FLOAT, 5e-4, 'arc length between two kept points of the '
              'executed path', unit='m', low=0.0, high=0.1, runtime=False),
    ParamSpec('path_points', Kind.INT, 2000, 'most points drawn of the admitted path (evenly '
              'spread over its setpoint knots)', low=2, high=100_000, runtime=False),
)
VIEW_TABLE = spec_table(VIEW_PARAMETERS)


class MarkerId:
    """The view's markers: (namespace, id), stable, so that each message replaces the last.

    Namespaces: ``mechanism`` (rails, sliders, struts, tool), ``z_slide``
    (a machine with a Z slide: its stroke and the tool at its height),
    ``work_area`` (the rectangle), ``workpiece_frame`` ({w}'s axes drawn in
    the base frame) and ``paths`` (admitted and executed).
    """

    RAILS = ('mechanism', 0)           # LINE_LIST: [A, A + Drho u1, B, B + Drho u2]
    SLIDER1 = ('mechanism', 1)         # CUBE at C, turned to alpha1
    SLIDER2 = ('mechanism', 2)         # CUBE at D, turned to alpha2
    STRUTS = ('mechanism', 3)          # LINE_LIST: [C, P, D, P]
    TOOL = ('mechanism', 4)            # SPHERE at P
    # With a Z slide (third joint): the tool at (P, z) on a line along base z
    # through P over z_range; the mechanism stays drawn in its plane z = 0.
    Z_STROKE = ('z_slide', 0)          # LINE_LIST: [(P, z_min), (P, z_max)]
    Z_TOOL = ('z_slide', 1)            # CUBE at (P, z): the Z slide's carriage
    WORK_AREA = ('work_area', 0)       # LINE_STRIP: closed rectangle
    WORKPIECE_AXES = ('workpiece_frame', 0)  # LINE_LIST: x_w (red), y_w (green)
    ADMITTED_PATH = ('paths', 0)       # LINE_STRIP, per-point colours by lambda
    EXECUTED_PATH = ('paths', 1)       # LINE_STRIP, one colour
