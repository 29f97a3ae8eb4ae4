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

"""One joint of the observer node: its configuration, certificate, stream and counters.

The node holds a :class:`Channel` per joint; :func:`channel_status` turns one into its
diagnostic status (:func:`~.diagnostics.status`) and starts the next counting period.
"""

from typing import Dict, Tuple

from diagnostic_msgs.msg import DiagnosticStatus

from . import diagnostics
from ..estimation.report import disturbance_report, noise_report
from ..estimation.stream import JOINT_TOPIC
from ..params.config import Config


class Channel:
    """One joint of the node: its configuration, certificate, stream and counters."""

    def __init__(self, joint: str, cfg: Config, cert, prefix: str):
        """Set up the joint's stream; ``prefix``: its own topics' prefix ('' or 'joint/')."""
        self.joint, self.prefix = joint, prefix
        self.stream = cfg.stream()
        self.cfg, self.cert, self.reports = cfg, cert, _report_fields(cfg, cert)
        self.rx_counts: Dict[str, int] = dict.fromkeys(self.stream.topics, 0)
        self.last_rx: Dict[str, float] = {}
        self.published = 0
        self.missing_reported = 0  # estimator.counts.missing at the last diagnostics

    def configure(self, cfg: Config, cert) -> None:
        """Apply an accepted configuration from the next sample on, keeping the estimate."""
        self.cfg, self.cert, self.reports = cfg, cert, _report_fields(cfg, cert)
        self.stream.reconfigure(**cfg.estimation())

    def topic(self, name: str) -> str:
        """Return the topic of one of the joint's inputs (joint_states is shared)."""
        return name if name == JOINT_TOPIC else self.prefix + name

    def take_period(self) -> diagnostics.Period:
        """Return what the diagnostics period saw, and start a new one."""
        e = self.stream.estimator
        mon = e.monitor
        out = diagnostics.Period(counts=self.stream.take_period(),
                                 received=dict(self.rx_counts),
                                 missing=e.counts.missing - self.missing_reported,
                                 monitor=mon.period)
        self.missing_reported = e.counts.missing
        mon.reset_period()
        for k in self.rx_counts:
            self.rx_counts[k] = 0
        return out


def _report_fields(cfg: Config, cert) -> dict:
    out = dict(noise_report(cfg))
    out.update(disturbance_report(cfg, cert))
    return out


def channel_status(ch: Channel, now: float, node_name: str, diag_period: float,
                   multi: bool, retune: Tuple[str, str] = ('idle', 'none')
                   ) -> DiagnosticStatus:
    """Return a joint's status (see :func:`diagnostics.status`); start a new period."""
    return diagnostics.status(ch, ch.take_period(), now, node_name, diag_period, multi,
                              retune)
