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

"""Message <-> core conversions: stamps to seconds, certificates and reports to messages."""

import math
from typing import Dict, List

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..errors import eigenvalues_text
from ..estimation.stream import NS


# Sensor-data QoS (best effort: matches reliable and best-effort publishers) with a deep
# queue: the default depth of 5 loses samples whenever a callback runs a little late.
SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.BEST_EFFORT)


def stamp_ns(stamp: Time) -> int:
    """Return a builtin_interfaces/Time as integer nanoseconds."""
    return int(stamp.sec) * NS + int(stamp.nanosec)


def to_stamp(ns: int) -> Time:
    """Return integer nanoseconds as builtin_interfaces/Time."""
    return Time(sec=int(ns // NS), nanosec=int(ns % NS))


def kv(key: str, value) -> KeyValue:
    """Return a diagnostic KeyValue; floats with 6 significant digits."""
    if isinstance(value, float):
        value = 'inf' if math.isinf(value) else f'{value:.6g}'
    return KeyValue(key=key, value=str(value))


def values_of(fields: Dict[str, object], prefix: str = '') -> List[KeyValue]:
    """Return a dict of report fields as diagnostic key/values."""
    return [kv(prefix + k, v) for k, v in fields.items()]


def certificate_values(cert) -> List[KeyValue]:
    """Return the certificate's fields as diagnostic key/values."""
    eig = eigenvalues_text(cert.eigenvalues)
    out = [kv('certificate.contracting', cert.contracting), kv('certificate.norm', cert.norm),
           kv('certificate.log_norm [1/s]', cert.log_norm),
           kv('certificate.rate [1/s]', cert.rate),
           kv('certificate.gershgorin_bound [1/s]', cert.gershgorin_bound),
           kv('certificate.peak_factor', cert.peak_factor),
           kv('certificate.peak_bound', cert.peak_bound),
           kv('certificate.eigenvalues [1/s]', eig),
           kv('certificate.reason', cert.reason)]
    if cert.discrete_norm is not None:
        out.append(kv('certificate.discrete_norm', cert.discrete_norm))
    return out


LEVEL_NAMES = {DiagnosticStatus.OK: 'OK', DiagnosticStatus.WARN: 'WARN',
               DiagnosticStatus.ERROR: 'ERROR', DiagnosticStatus.STALE: 'STALE'}
