"""Record a simulated run as a rosbag2 bag: what the simulator node publishes, offline.

``record CONFIG --duration S --out BAG`` simulates the configured motor, drive and
sensors and writes the measured topics (``/joint_states``; ``/armature_current`` etc. as
std_msgs/Float64, or the current as the JointState's effort with ``io.current_source:
effort``; the voltages only with a voltage drive) and the truth (``/true_state``:
position, velocity, effort = load torque; ``/true_<current>``) into a rosbag2 MCAP bag,
with the parameter file in its custom_data.
"""

import time
from typing import Optional

from .bag import BagWriter, joint_state
from .config import load_config
from .simulation import run_plant

JOINT = 'sensor_msgs/msg/JointState'
FLOAT = 'std_msgs/msg/Float64'
CONFIG_KEY = 'dcmotor_observer.params_file'


def record(config_path: str, duration: float, out: str, start_ns: Optional[int] = None,
           node: str = 'simulator') -> dict:
    """Simulate the configured motor and write the simulator's topics to bag ``out``."""
    cfg = load_config(config_path, node, observer=False)
    dt = 1.0 / cfg['simulator.rate']
    run = run_plant(cfg.scenario(), duration, dt)
    start = time.time_ns() // 10 ** 9 * 10 ** 9 if start_ns is None else int(start_ns)
    joint = cfg['io.joint_name']
    effort = cfg['io.current_source'] == 'effort'
    with open(config_path, encoding='utf-8') as f:
        custom = {CONFIG_KEY: f.read()}
    voltages = [n for n in cfg.plant().input_names if n in run.measured]
    currents = [n for n in ('armature_current', 'field_current') if n in run.measured]
    scalars = voltages + [n for n in currents if not (effort and n == 'armature_current')]
    with BagWriter(out, custom) as w:
        for k, tk in enumerate(run.t):
            ns = start + int(round(tk * 1e9))
            # the simulator node's order: held inputs, then the trigger, then the truth
            for n in scalars:
                w.write('/' + n, FLOAT, {'data': float(run.measured[n][k])}, ns)
            eff = [float(run.measured['armature_current'][k]) / cfg['io.effort_scale']] \
                if effort else []
            w.write('/joint_states', JOINT,
                    joint_state(ns, joint, [float(run.measured['position'][k])], (), eff), ns)
            w.write('/true_state', JOINT,
                    joint_state(ns, joint, [float(run.true['position'][k])],
                                [float(run.true['velocity'][k])],
                                [float(run.true['load_torque'][k])]), ns)
            for n in currents:
                w.write('/true_' + n, FLOAT, {'data': float(run.true[n][k])}, ns)
        topics = sorted(w._counts)
    return {'bag': out, 'samples': len(run.t), 'duration [s]': duration, 'topics': topics}
