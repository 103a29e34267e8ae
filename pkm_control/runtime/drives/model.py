"""One slider's drive: the position loop of the configured model, saturation, end stops.

With reference r (the command, see :mod:`~pkm_control.runtime.drives.commands`)
and velocity feed-forward v_r (the command's velocity, times
``velocity_feedforward`` = k_ff):

* ``second_order``: a position loop with natural frequency w_n =
  ``bandwidth`` (rad/s) and damping ratio zeta = ``damping``,
  a = w_n^2 (r - x) + 2 zeta w_n (k_ff v_r - v).
  Step response: overshoot exp(-pi zeta / sqrt(1 - zeta^2)) for zeta < 1;
  ramp (rate R) following error 2 zeta (1 - k_ff) R / w_n.
* ``first_order``: a velocity-commanding loop with corner frequency
  w_b = ``bandwidth`` (rad/s), v = w_b (r - x) + k_ff v_r: step response
  1 - exp(-w_b t), ramp following error (1 - k_ff) R / w_b.
* ``ideal``: the slider is where the reference is, at its velocity.

While the model is linear each step uses the exact solution of the
continuous system over the step (the matrix exponential), so responses
match the textbook formulas to rounding, independent of the step size.
When the linear step would exceed the velocity limit ``max_velocity`` or
the acceleration limit ``max_acceleration``, the step is integrated exactly
at the saturated acceleration instead, clipping the velocity at its limit
within the step.  Hard end stops at [0, Drho]: a slider that overshoots
onto a stop is stopped there (velocity zeroed, contact counted).
"""

from __future__ import annotations

import math

from pkm_control.runtime.drives.config import END_STOP_TOLERANCE, DriveConfig, DriveModel

__all__ = ['second_order_transition', 'SliderDrive']


def second_order_transition(natural_frequency: float, damping: float, dt: float):
    """exp(M dt) for M = [[0, 1], [-w^2, -2 zeta w]], entries (p00, p01, p10, p11).

    With mu = -zeta w and N = M - mu I, N^2 = delta I, delta = w^2 (zeta^2 - 1),
    so exp(M t) = exp(mu t) (c I + s N) with c, s the (hyperbolic) cosine and
    sine of sqrt(|delta|) t (s divided by sqrt(|delta|)).

    :param natural_frequency: w (rad/s).
    :param damping: zeta.
    :param dt: The step (s).
    """
    w, z = natural_frequency, damping
    mu = -z * w
    delta = w * w * (z * z - 1.0)
    root = math.sqrt(abs(delta))
    if root * dt < 1e-8:  # critically damped (to rounding): the series limit
        c, s = 1.0, dt
    elif delta > 0.0:
        c, s = math.cosh(root * dt), math.sinh(root * dt) / root
    else:
        c, s = math.cos(root * dt), math.sin(root * dt) / root
    e = math.exp(mu * dt)
    # N = [[-mu, 1], [-w^2, -2 zeta w - mu]] = [[z w, 1], [-w^2, -z w]].
    return (e * (c + s * z * w), e * s, -e * s * w * w, e * (c - s * z * w))


class SliderDrive:
    """The true state of one joint (a slider, or the Z slide) and its drive, at a fixed step.

    :param config: The drives' configuration.
    :param axis: Which joint (0, 1 the sliders, 2 the Z slide): picks its
        saturation limits and its end stops ([0, Drho], or z_range).
    :param start: Start position (m), inside its end stops.
    """

    def __init__(self, config: DriveConfig, axis: int, start: float):
        self.position = start    # m
        self.velocity = 0.0      # m/s
        self._model = config.model
        self._low, self._high = config.bounds[axis]
        self._dt = config.integration_step
        self._w, self._zeta = config.bandwidth, config.damping
        self._v_max = config.max_velocity[axis]
        self._a_max = config.max_acceleration[axis]
        kff = config.velocity_feedforward
        if self._model is DriveModel.SECOND_ORDER:
            self._transition = second_order_transition(self._w, self._zeta, self._dt)
            # Equilibrium offset of x from r under feed-forward v_r: 2 zeta k_ff v_r / w_n.
            self._feedforward_offset = 2.0 * self._zeta * kff / self._w
        else:
            self._decay = math.exp(-self._w * self._dt)
            self._feedforward_offset = kff / self._w
        self.clear_latches()

    def clear_latches(self) -> None:
        """Forget the end-stop contact count and flags (a fault reset)."""
        self.end_stop_hits = 0     # contacts with a stop since the last reset
        self.in_contact = False    # pushed onto a stop in the last step
        self.at_end_stop = False   # within END_STOP_TOLERANCE of a stop

    def step(self, reference: float, reference_velocity: float) -> None:
        """One fixed step towards ``reference`` (m) with feed-forward velocity (m/s)."""
        if self._model is DriveModel.IDEAL:
            self.position, self.velocity = reference, reference_velocity
        elif self._model is DriveModel.SECOND_ORDER:
            self._step_second_order(reference, reference_velocity)
        else:
            self._step_first_order(reference, reference_velocity)
        self._end_stop()

    def stall(self) -> None:
        """One step mechanically blocked: no motion, whatever the reference."""
        self.velocity = 0.0

    def _step_second_order(self, reference: float, reference_velocity: float) -> None:
        w, z, a_max, v_max = self._w, self._zeta, self._a_max, self._v_max
        x, v = self.position, self.velocity
        target = reference + self._feedforward_offset * reference_velocity
        p00, p01, p10, p11 = self._transition
        error = x - target
        accel_start = -w * w * error - 2.0 * z * w * v
        x_new = target + p00 * error + p01 * v
        v_new = p10 * error + p11 * v
        accel_end = -w * w * (x_new - target) - 2.0 * z * w * v_new
        if abs(accel_start) <= a_max and abs(accel_end) <= a_max and abs(v_new) <= v_max:
            self.position, self.velocity = x_new, v_new
        else:
            self._saturated_step(min(max(accel_start, -a_max), a_max))

    def _step_first_order(self, reference: float, reference_velocity: float) -> None:
        w, a_max, v_max = self._w, self._a_max, self._v_max
        x, v = self.position, self.velocity
        target = reference + self._feedforward_offset * reference_velocity
        v_wanted = -w * (x - target)
        x_new = target + self._decay * (x - target)
        v_new = -w * (x_new - target)
        # Linear while the velocity changes by at most a_max dt over the step
        # (a command may make the ideal first-order velocity jump) and the
        # exponential decay's own acceleration w v stays within a_max.
        if (abs(v_new - v) <= a_max * self._dt and abs(w * v_wanted) <= a_max
                and abs(v_wanted) <= v_max and abs(v_new) <= v_max):
            self.position, self.velocity = x_new, v_new
        else:
            v_goal = min(max(v_wanted, -v_max), v_max)
            self._saturated_step(min(max((v_goal - v) / self._dt, -a_max), a_max))

    def _saturated_step(self, accel: float) -> None:
        """One step at constant acceleration (m/s^2), velocity clipped at +-v_max within it."""
        dt, v_max = self._dt, self._v_max
        x, v = self.position, self.velocity
        v_new = v + accel * dt
        if abs(v_new) > v_max:
            v_limit = math.copysign(v_max, v_new)
            t_reach = (v_limit - v) / accel if accel != 0.0 else 0.0
            t_reach = min(max(t_reach, 0.0), dt)
            x += v * t_reach + 0.5 * accel * t_reach * t_reach + v_limit * (dt - t_reach)
            v = v_limit
        else:
            x += v * dt + 0.5 * accel * dt * dt
            v = v_new
        self.position, self.velocity = x, v

    def _end_stop(self) -> None:
        low, high = self._low, self._high
        x, v = self.position, self.velocity
        hit = False
        if x < low:
            x, hit = low, True
            v = max(v, 0.0)
        elif x > high:
            x, hit = high, True
            v = min(v, 0.0)
        if hit:
            if not self.in_contact:
                self.end_stop_hits += 1
            self.position, self.velocity = x, v
        self.in_contact = hit
        self.at_end_stop = x <= low + END_STOP_TOLERANCE or x >= high - END_STOP_TOLERANCE
