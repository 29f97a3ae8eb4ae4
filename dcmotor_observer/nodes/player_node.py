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

"""The player node: publish a bag's messages at their recorded times (no ros2 bag needed).

``ros2 run dcmotor_observer player --ros-args -p player.bag:=<folder or .mcap>``
publishes every topic of the bag with its recorded type (raw CDR, unchanged), in log-time
order, spaced as recorded, scaled by ``player.rate``; at the end it exits with status 0,
unless ``player.loop`` starts it again (the observer then sees time jump back and
resets); ``player.publish_clock`` publishes the log times on /clock for
``use_sim_time``. Damaged bags play up to the damage, with a warning.
"""

import importlib
from typing import Optional

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from . import params
from .conversions import SENSOR_QOS, to_stamp
from .params import StartupError
from .runner import main_for, StopFlag
from ..io.bag import BagReader
from ..params.schema import NODES


def message_class(msgtype: str):
    """Return the Python class of a ROS type name such as 'std_msgs/msg/Float64'."""
    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


class PlayerNode(Node):
    """Bag player (see the module docstring)."""

    def __init__(self, node_name: str = 'player', stop: Optional[StopFlag] = None,
                 **kwargs):
        """Open the bag and set up one publisher per topic."""
        super().__init__(node_name, **kwargs)
        self._stop = stop
        cfg = params.load(self, NODES['player'], observer=False)
        try:
            if not cfg['player.bag']:
                raise ValueError("player.bag: '' must name a bag folder or an .mcap file")
            self.reader = BagReader(cfg['player.bag'])
        except ValueError as e:
            raise StartupError(f'bad parameters: {e}') from e
        self.rate = cfg['player.rate']
        self.loop = cfg['player.loop']
        self.wait = cfg['player.wait_for_subscriber']
        self._clock = self.create_publisher(ClockMsg, '/clock', 10) \
            if cfg['player.publish_clock'] else None
        self._pubs = {}
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._said_waiting = False
        self._start()
        self.published = 0
        self.loops = 0
        self.done = False
        self._timer = self.create_timer(1e-3, self._tick, clock=self._steady)

    def _start(self) -> None:
        self._it = self.reader.messages()
        self._next = next(self._it, None)
        self._t0_log = self._next.log_time if self._next is not None else 0
        self._t0_wall = None

    def _publisher(self, msg):
        pub = self._pubs.get(msg.topic)
        if pub is None:
            try:
                cls = message_class(msg.msgtype)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warn(f'{msg.topic}: type {msg.msgtype} unknown here; '
                                       'not played')
                pub = self._pubs[msg.topic] = False
                return pub
            pub = self._pubs[msg.topic] = self.create_publisher(cls, msg.topic, SENSOR_QOS)
        return pub

    def _tick(self) -> None:
        if self._next is not None and self._t0_wall is None:
            self._publisher(self._next)
            if self.wait and not any(p and p.get_subscription_count()
                                     for p in self._pubs.values()):
                if not self._said_waiting:
                    self._said_waiting = True
                    self.get_logger().info("waiting for a subscriber of the bag's topics "
                                           '(player.wait_for_subscriber)')
                return
            self._t0_wall = self._steady.now().nanoseconds
        now = self._steady.now().nanoseconds
        while self._next is not None:
            due = self._t0_wall + (self._next.log_time - self._t0_log) / self.rate
            if due > now:
                return
            m = self._next
            pub = self._publisher(m)
            if self._clock is not None:
                self._clock.publish(ClockMsg(clock=to_stamp(m.log_time)))
            if pub:
                pub.publish(m.data)
                self.published += 1
            self._next = next(self._it, None)
        for w in self.reader.report.warnings:
            self.get_logger().warn(w)
        if self.loop and self.published:
            self.loops += 1
            self.reader.report.warnings.clear()
            self._start()
            self._t0_wall = now
        elif not self.done:
            self.done = True
            self._timer.cancel()
            self.get_logger().info(f'played {self.published} messages: done')
            if self._stop is not None:  # a moment for the last messages to leave, then exit
                self._end = self.create_timer(0.5, lambda: self._stop.set('played the bag'),
                                              clock=self._steady)


main = main_for(PlayerNode)


if __name__ == '__main__':
    main()
