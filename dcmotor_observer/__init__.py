"""Contraction-tuned output-injection velocity observers for DC motors.

The pure core (no ROS): :mod:`system`, :mod:`motors`, :mod:`contraction`,
:mod:`tuning`, :mod:`design`, :mod:`observer`, :mod:`estimator`,
:mod:`simulation`, :mod:`config`. The ROS 2 shell lives in
:mod:`dcmotor_observer.nodes`.
"""

__version__ = '0.1.0'
