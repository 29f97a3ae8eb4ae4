"""Messages in arrival order -> samples: the one path of the live node and the replay.

A :class:`SampleStream` receives the measured signals as they arrive (a joint
position with its stamp, or a scalar such as a current), holds the latest value of
every non-trigger signal, and turns each trigger into a sample for the
:class:`~dcmotor_observer.estimator.Estimator`. The observer node feeds it from
subscriptions and processes every sample at once; the replay feeds it from a bag in
log-time order and processes the samples in large batches. Both call the same
functions with the same times, so their estimates agree.
"""

from collections import Counter
from typing import Dict, List, Optional, Sequence

import numpy as np

from .design import ObserverDesign
from .estimator import EstimateBatch, Estimator, Limits, SampleAssembler

NS = 1_000_000_000
HELD_SIGNALS = ('armature_current', 'field_current', 'armature_voltage', 'field_voltage',
                'load_torque')
# estimates published (live) and written (replay) as estimate/<name>, where a model has them
ESTIMATED_SIGNALS = ('armature_current', 'field_current', 'load_torque')


class TimeBase:
    """Seconds relative to an origin, so float64 keeps nanosecond resolution.

    The origin is the whole second of the first stamp seen: an epoch stamp in float64
    seconds would resolve only about 0.2 us.
    """

    def __init__(self):
        """Start without an origin; the first stamp sets it."""
        self.origin_ns: Optional[int] = None

    def seconds(self, ns: int) -> float:
        """Return ns as seconds since the origin."""
        if self.origin_ns is None:
            self.origin_ns = (int(ns) // NS) * NS
        return (int(ns) - self.origin_ns) / NS


class SampleStream:
    """Assemble samples from messages and estimate; see the module docstring."""

    def __init__(self, design: ObserverDesign, limits: Limits, joint: str):
        """Set up the estimator and the assembler for the design's signals."""
        self.estimator = Estimator(design, limits)
        self.joint = joint
        self.time = TimeBase()
        signals = design.model.signals
        self.trigger = ('position',) if 'position' in signals else ('armature_current',)
        self.assembler = SampleAssembler(signals, self.trigger, limits.stale_timeout)
        self.skips: Counter = Counter()  # reasons found before the estimator
        self.last_sample: Optional[Dict[str, float]] = None

    @property
    def trigger_topic(self) -> str:
        """Return the topic whose messages make samples."""
        return 'joint_states' if self.trigger == ('position',) else self.trigger[0]

    def held_topics(self) -> List[str]:
        """Return the scalar topics to subscribe to (the known load torque always)."""
        signals = self.estimator.design.model.signals
        return [n for n in HELD_SIGNALS if n in signals or n == 'load_torque']

    def joint_state(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float],
                    rx_ns: int) -> Optional[Dict[str, float]]:
        """Take a JointState (stamp 0: use rx_ns); return the sample or None (counted)."""
        try:
            k = list(names).index(self.joint)
        except ValueError:
            self.skips[f'missing_joint:{self.joint}'] += 1
            return None
        if k >= len(positions):
            self.skips['short_position_array'] += 1
            return None
        return self._trigger(stamp_ns or rx_ns, {'position': float(positions[k])}, rx_ns)

    def scalar(self, name: str, value: float, rx_ns: int) -> Optional[Dict[str, float]]:
        """Take a scalar signal received at rx_ns; return a sample if it is the trigger."""
        if name in self.trigger:
            return self._trigger(rx_ns, {name: float(value)}, rx_ns)
        self.assembler.hold(name, float(value), rx_ns / NS)
        return None

    def _trigger(self, ns: int, values: Dict[str, float], rx_ns: int):
        sample, why = self.assembler.trigger(self.time.seconds(ns), values, rx_ns / NS)
        if sample is None:
            self.skips[why] += 1
            return None
        sample['stamp_ns'] = ns
        self.last_sample = sample
        return sample

    def process(self, samples: List[Dict[str, float]]) -> EstimateBatch:
        """Estimate over assembled samples (any number: one live, many in a replay)."""
        keys = [k for k in samples[0] if k != 'stamp_ns'] if samples else ['t']
        return self.estimator.process({k: np.array([s[k] for s in samples], dtype=float)
                                       for k in keys})

    def process_one(self, sample: Dict[str, float]) -> Optional[Dict[str, float]]:
        """Estimate from one assembled sample (the live path).

        Return the physical estimate, or None when the estimator skipped it
        (counted); equal to ``process([sample])``.
        """
        return self.estimator.process_one(sample)

    def reset(self) -> EstimateBatch:
        """Forget the estimate and re-initialise it from the latest sample, if any."""
        self.estimator.reset()
        if self.last_sample is None:
            return self.process([])
        return self.process([self.last_sample])

    @property
    def counts(self) -> Counter:
        """Return every skip reason with its count (message level and sample level)."""
        return self.skips + self.estimator.counts
