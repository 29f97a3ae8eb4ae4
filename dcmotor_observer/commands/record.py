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

"""Record a simulated run as a rosbag2 bag: what the simulator node publishes, offline.

``record CONFIG --duration S --out BAG`` simulates the configured motor, drive and
sensors and writes the measured topics (``/joint_states``; ``/armature_current`` etc. as
std_msgs/Float64, or the current as the JointState's effort with ``io.current_source:
effort``; the voltages only with a voltage drive) and the truth (``/true_state``:
position, velocity, effort = load torque; ``/true_<current>``) into a rosbag2 MCAP bag,
with the parameter file in its custom_data.

A many-joint file (``io.joint_names``) is recorded as the simulator node publishes it: one
``/joint_states`` and one ``/true_state`` with every joint, and each joint's scalar topics
under its name (``/<joint>/armature_current``, ``/<joint>/true_armature_current``); joint
k's noise is seeded [simulator.seed, k]. The joints share one simulator.rate.
"""

import time
from typing import Optional

from ..io.bag import BagWriter, CONFIG_KEY, FLOAT64, JOINT_STATE, joint_state
from ..params import paramfile
from ..params.config import load_joints
from ..params.joints import is_multi
from ..sim.simulation import run_plant


def record(config_path: str, duration: float, out: str, start_ns: Optional[int] = None,
           node: str = 'simulator') -> dict:
    """Simulate the configured motor(s) and write the simulator's topics to bag ``out``."""
    cfgs = load_joints(config_path, node, observer=False)
    multi = is_multi(paramfile.load(config_path, node))
    rates = sorted({c['simulator.rate'] for c in cfgs.values()})
    if len(rates) > 1:
        raise ValueError(f'simulator.rate: the joints have different rates {rates}; one '
                         'JointState carries them all: give them one rate')
    dt = 1.0 / rates[0]
    runs = {j: run_plant(c.scenario(), duration, dt,
                         seed=[c['simulator.seed'], k] if multi else None)
            for k, (j, c) in enumerate(cfgs.items())}
    start = time.time_ns() // 10 ** 9 * 10 ** 9 if start_ns is None else int(start_ns)
    with open(config_path, encoding='utf-8') as f:
        custom = {CONFIG_KEY: f.read()}
    joints = list(cfgs)
    effort = {j: c['io.current_source'] == 'effort' for j, c in cfgs.items()}
    scalars, currents = {}, {}
    for j, c in cfgs.items():
        run = runs[j]
        currents[j] = [n for n in ('armature_current', 'field_current') if n in run.measured]
        volts = [n for n in c.plant().input_names if n in run.measured]
        scalars[j] = volts + [n for n in currents[j]
                              if not (effort[j] and n == 'armature_current')]
    prefix = {j: f'/{j}/' if multi else '/' for j in joints}
    any_effort = any(effort.values())  # an effort array is full or empty: every joint's
    t = runs[joints[0]].t
    stamps = runs[joints[0]].stamps  # the joints share one JointState: its stamps
    with BagWriter(out, custom) as w:
        for k, tk in enumerate(stamps):
            ns = start + int(round(tk * 1e9))
            # the simulator node's order: held inputs, then the trigger, then the truth
            for j in joints:
                for n in scalars[j]:
                    w.write(prefix[j] + n, FLOAT64, {'data': float(runs[j].measured[n][k])}, ns)
            eff = [float(runs[j].measured['armature_current'][k]) / cfgs[j]['io.effort_scale']
                   for j in joints] if any_effort else []
            w.write('/joint_states', JOINT_STATE,
                    joint_state(ns, joints, [float(runs[j].measured['position'][k])
                                             for j in joints], (), eff), ns)
            w.write('/true_state', JOINT_STATE,
                    joint_state(ns, joints, [float(runs[j].true['position'][k]) for j in joints],
                                [float(runs[j].true['velocity'][k]) for j in joints],
                                [float(runs[j].true['load_torque'][k]) for j in joints]), ns)
            for j in joints:
                for n in currents[j]:
                    w.write(prefix[j] + 'true_' + n, FLOAT64,
                            {'data': float(runs[j].true[n][k])}, ns)
        topics = sorted(w.topics)
    return {'bag': out, 'samples': len(t), 'duration [s]': duration, 'topics': topics,
            **({'joints': joints} if multi else {})}
