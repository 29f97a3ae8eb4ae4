# Copyright 2026 The dcmotor_observer authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""A joint's diagnostic status, from what it saw in one period: pure functions.

:func:`status` turns a joint's state (its :class:`~.channel.Channel`: the
configuration, certificate, stream, receive times) and one :class:`Period` (taken by
``Channel.take_period``, which starts the next) into a ``DiagnosticStatus``: the values
(certificate, rates, ages, counts, skips, events, monitor, retune) and the level:

* STALE: the trigger topic is silent past ``limits.stale_timeout``, or every JointState
  lacks the joint;
* ERROR: inputs arrive but no sample was usable;
* WARN: a monitor finding, gains that do not contract, a sample period beyond the gains'
  max spacing, silent inputs, skipped samples, samples missing by the stamps;
* OK: the rate, the certified rate and the predicted velocity noise.
"""

from dataclasses import dataclass
import math
from typing import Counter, Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticStatus

from .conversions import certificate_values, kv, LEVEL_NAMES, values_of
from ..estimation.monitor import MonitorState
from ..estimation.report import inconsistency, optimism, spacing
from ..estimation.stream import JOINT_TOPIC


@dataclass
class Period:
    """What one diagnostics period saw.

    counts: skip reasons and 'accepted' (SampleStream.take_period); received: messages
    per input topic; missing: samples missing by the stamps; monitor: the residual
    monitor's period state.
    """

    counts: Counter
    received: Dict[str, int]
    missing: int
    monitor: MonitorState


def status(ch, p: Period, now: float, node_name: str, diag_period: float, multi: bool,
           retune: Tuple[str, str] = ('idle', 'none')) -> DiagnosticStatus:
    """Return a joint's status: certificate, rates, skips, monitor, retune, level."""
    name = f'{node_name}: velocity observer' + (f' {ch.joint}' if multi else '')
    st = DiagnosticStatus(name=name, hardware_id=ch.joint)
    st.values = values(ch, p, now, diag_period, retune)
    st.level, message = level(ch, p, now, diag_period)
    if retune[0] != 'idle':
        message += '; retune in progress: the gains in use estimate until it is done'
    st.message = f'{LEVEL_NAMES[st.level]}: {message}'
    return st


def values(ch, p: Period, now: float, diag_period: float, retune: Tuple[str, str]) -> list:
    """Return the status's key-values, in their order."""
    out = certificate_values(ch.cert) + values_of(ch.reports)
    for topic in ch.stream.topics:
        out.append(kv(f'rate.{ch.topic(topic)} [Hz]', p.received[topic] / diag_period))
        age = now - ch.last_rx[topic] if topic in ch.last_rx else math.inf
        out.append(kv(f'age.{ch.topic(topic)} [s]', age))
    e = ch.stream.estimator
    out.append(kv('samples.accepted', e.accepted))
    out.append(kv('samples.published', ch.published))
    out.append(kv('samples.missing_by_stamps', e.counts.missing))
    for reason, n in sorted(ch.stream.counts.items()):
        out.append(kv(f'skipped.{reason}', n))
    for event, n in sorted(e.events.items()):
        out.append(kv(f'events.{event}', n))
    out.append(kv('skipped_last_period', skipped(p)))
    mon = e.monitor
    for out_name, r in zip(mon.s.output_names, p.monitor.last_ratio):
        out.append(kv(f'monitor.residual_ratio.{out_name}', r))
    out.append(kv('monitor.max_residual_ratio_last_period', p.monitor.max_ratio))
    out.append(kv('monitor.max_mean_residual_ratio_last_period', p.monitor.max_bias))
    out.append(kv('monitor.inconsistent_time [s]', mon.state.inconsistent_time))
    for out_name, r, w in zip(mon.s.output_names, mon.run_ratio(), mon.state.window_ratio):
        out.append(kv(f'monitor.run_ratio.{out_name}', r))
        out.append(kv(f'monitor.window_ratio.{out_name}', w))
    out.append(kv('retune', retune[0]))
    out.append(kv('retune.last', retune[1]))
    return out


def skipped(p: Period) -> int:
    """Return how many samples the period skipped."""
    return sum(n for k, n in p.counts.items() if k != 'accepted')


def finding(ch, p: Period) -> Optional[str]:
    """Return what the residual monitor found in the period and the run, or None."""
    mon = ch.stream.estimator.monitor
    found = inconsistency(p.monitor, mon.s, ch.cfg.design.estimate_load)
    too_low = optimism(mon.state, mon.run_ratio(), mon.s)
    if too_low:
        found = f'{found}; {too_low}' if found else too_low
    return found


def silent_inputs(ch, now: float) -> List[str]:
    """Return the input topics silent past limits.stale_timeout (the load is optional)."""
    stale = ch.cfg.limits.stale_timeout
    return [ch.topic(t) for t in ch.stream.topics if t != 'load_torque' and
            now - ch.last_rx.get(t, -math.inf) > stale]


def level(ch, p: Period, now: float, diag_period: float) -> Tuple[int, str]:
    """Return the status level and its message (the module docstring's order)."""
    trigger = ch.stream.trigger_topic
    silent = now - ch.last_rx.get(trigger, -math.inf)
    missing = silent_inputs(ch, now)
    also = f'; silent inputs: {", ".join(missing)}' if missing else ''
    accepted = p.counts.get('accepted', 0)
    if silent > ch.cfg.limits.stale_timeout:
        return DiagnosticStatus.STALE, (f'no {ch.topic(trigger)} for {silent:.3g} s'
                                        if math.isfinite(silent) else
                                        f'no {ch.topic(trigger)} received yet') + also
    if trigger == JOINT_TOPIC and p.received[trigger] and not accepted and \
            _never_there(p, ch.joint):
        return DiagnosticStatus.STALE, f'{JOINT_TOPIC} arrive without joint {ch.joint}' + also
    if p.received[trigger] and not accepted:
        return DiagnosticStatus.ERROR, ('inputs arrive but no sample was usable (most '
                                        f'often: {_most(p)}){also}')
    parts = warnings(ch, p, missing)
    if parts:
        return DiagnosticStatus.WARN, '; '.join(parts)
    return DiagnosticStatus.OK, (f'{accepted / diag_period:.0f} samples/s, certified rate '
                                 f'{ch.cert.rate:.4g} 1/s, predicted velocity noise '
                                 f'{ch.cfg.prediction.velocity_std:.3g} rad/s')


def warnings(ch, p: Period, missing: List[str]) -> List[str]:
    """Return the period's warnings, in their order (none: the status is OK)."""
    parts = []
    found = finding(ch, p)
    if found:
        parts.append(found)
    if not ch.cert.contracting:
        parts.append('gains do not contract (allowed by observer.allow_non_contracting)')
    too_long = spacing(ch.cfg.design, ch.cfg.limits.sample_period)
    if too_long:
        parts.append(too_long)
    if missing:
        parts.append(f'silent inputs: {", ".join(missing)}')
    n = skipped(p)
    if n:
        parts.append(f'{n} samples skipped (most often: {_most(p)})')
    if p.missing:
        parts.append(f'{p.missing} samples missing by the stamps (steps over 1.5 x '
                     f'observer.sample_period = {ch.cfg.limits.sample_period:g} s): lost '
                     'before this node (transport, driver, an overloaded machine), or '
                     "sample_period is not the drive's period")
    return parts


def _never_there(p: Period, joint: str) -> bool:
    """Return whether every JointState of the period lacked the joint (it is not there)."""
    skips = {k: n for k, n in p.counts.items() if k != 'accepted'}
    return bool(skips) and set(skips) == {f'missing_joint:{joint}'}


def _most(p: Period) -> str:
    skips = {k: n for k, n in p.counts.items() if k != 'accepted'}
    return max(skips.items(), key=lambda kv_: kv_[1])[0] if skips else '?'
