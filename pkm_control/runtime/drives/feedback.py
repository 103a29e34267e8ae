"""What the drives' encoders report: the true state, measured, delayed, dropped or frozen.

A sample (what a JointState would carry) is the position quantised to
``encoder_resolution`` (m) after adding Gaussian noise of standard
deviation ``noise_stddev`` (m) from a generator seeded with
``random_seed`` (neither in the ideal model); the velocity is the model's;
its time is the model time it is taken at.  The feedback faults of
:class:`~pkm_control.runtime.drives.config.Faults` act here:

* ``frozen_feedback``: the sample taken when the fault was set, repeated
  (values stuck, times advancing);
* ``feedback_dropped``: no sample at all;
* ``feedback_delay`` (s): the values are that old (the time still says
  now, as with transport latency that the drive does not timestamp);
* ``drop_fraction``: each sample is dropped with that probability (its own
  seeded generator, independent of the noise).
"""

from __future__ import annotations

import collections
import math
import random
from typing import NamedTuple, Optional, Sequence, Tuple

from pkm_control.runtime.drives.config import (MAX_FEEDBACK_DELAY, DriveConfig, DriveModel,
                                               Faults)

__all__ = ['Feedback', 'FeedbackChannel']


class Feedback(NamedTuple):
    """One measured sample: model time (s), positions (m), velocities (m/s)."""

    time: float
    position: Tuple[float, float]
    velocity: Tuple[float, float]


class FeedbackChannel:
    """The history of the true state and the samples made from it.

    :param config: The drives' configuration (step, measurement, seed).
    """

    def __init__(self, config: DriveConfig):
        self._dt = config.integration_step
        self._measured = config.model is not DriveModel.IDEAL
        self._sigma = config.noise_stddev
        self._resolution = config.encoder_resolution
        self._noise = random.Random(f'{config.random_seed}:noise')
        self._drops = random.Random(f'{config.random_seed}:drops')
        # (time, positions, velocities) per step, as far back as the longest delay.
        self._history = collections.deque(
            maxlen=int(math.ceil(MAX_FEEDBACK_DELAY / self._dt)) + 2)
        self._faults = Faults()
        self._frozen = None   # the Feedback a stuck encoder repeats
        self.samples_sent = 0
        self.samples_dropped = 0

    def record(self, time: float, position: Sequence[float], velocity: Sequence[float]) -> None:
        """Append the true state at model time ``time`` (s); one call per step."""
        self._history.append((time, tuple(position), tuple(velocity)))

    def restart(self) -> None:
        """Forget the history: after a jump of the model time it has no uniform spacing."""
        self._history.clear()

    def set_faults(self, faults: Faults, time: float) -> None:
        """Replace the feedback faults, effective from model time ``time`` (s)."""
        if faults.frozen_feedback and self._frozen is None:
            # The sample a stuck encoder keeps repeating: the current one.
            self._frozen = self._measure(self._delayed_state(), time)
        elif not faults.frozen_feedback:
            self._frozen = None
        self._faults = faults

    def sample(self, time: float) -> Optional[Feedback]:
        """The sample to publish at model time ``time`` (s), or None when it is dropped.

        Each call is one message: the drop probability applies per call.
        """
        faults = self._faults
        if faults.feedback_dropped or (faults.drop_fraction > 0.0
                                       and self._drops.random() < faults.drop_fraction):
            self.samples_dropped += 1
            return None
        self.samples_sent += 1
        if self._frozen is not None:
            return self._frozen._replace(time=time)
        return self._measure(self._delayed_state(), time)

    def _delayed_state(self):
        delay = self._faults.feedback_delay
        if delay <= 0.0:
            return self._history[-1]
        back = int(round(delay / self._dt))
        return self._history[-1 - back] if back < len(self._history) else self._history[0]

    def _measure(self, state, time: float) -> Feedback:
        _, true_positions, velocities = state
        positions = list(true_positions)
        if self._measured:
            sigma, resolution = self._sigma, self._resolution
            for i in range(len(positions)):
                if sigma > 0.0:
                    positions[i] += self._noise.gauss(0.0, sigma)
                if resolution > 0.0:
                    positions[i] = math.floor(positions[i] / resolution + 0.5) * resolution
        return Feedback(time, tuple(positions), velocities)
