"""Contraction-certified output-injection velocity observers for DC motors.

The pure core (no ROS): models (:mod:`motors`, :mod:`system`), certificates
(:mod:`contraction`), the noise prediction (:mod:`noise`), tuning (:mod:`tuning`), the
design (:mod:`design`), the sampled observer (:mod:`observer`), the per-sample estimator
(:mod:`estimator`), identification (:mod:`identify`), simulation (:mod:`simulation`),
the configuration (:mod:`schema`, :mod:`paramfile`, :mod:`config`), bags (:mod:`bag`).
The ROS 2 shell lives in :mod:`dcmotor_observer.nodes`. The version is package.xml's.
"""

try:
    from importlib.metadata import version as _version
    __version__ = _version('dcmotor_observer')
except Exception:  # not installed (a source checkout on sys.path)
    __version__ = 'unknown'
