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

"""What tune, the diagnostics and replay say about a configuration, written once.

* :func:`disturbance_report`: the certificate's disturbance bound, the velocity error an
  unmodelled torque of ``observer.disturbance_torque`` can cause (docs/tuning.md);
* :func:`noise_report`: the velocity error the declared noise predicts;
* :func:`inconsistency`: the residual monitor's finding in words, with a hint;
* :func:`optimism`: its slow check: the predicted errors too low, and by how much;
* :func:`losses`: the samples a whole run skipped or never got, when they are many;
* :func:`data_causes`: wrapped positions and stamps that step back, which explain large
  residuals (the finding then names them, not a wrong model);
* :func:`sampled_data`, :func:`spacing`: what the certificate covers between samples, and
  a warning for a sample period beyond the hold's reach.
"""

from collections import Counter
import math
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

from .monitor import BIAS_Z, MonitorSettings, MonitorState
from ..model.contraction import Certificate
from ..model.design import ObserverDesign


LOSS_SHARE = 0.01  # a run that skipped or missed more of its samples than this warns


def losses(skipped: Mapping[str, int], accepted: int, missing: int, sample_period: float,
           share: float = LOSS_SHARE) -> List[str]:
    """Return warnings for a run that skipped, or never got, more than ``share`` of its samples.

    ``skipped``: reason -> count; ``missing``: the samples the stamps say never arrived
    (steps over 1.5 sample periods). The estimates then cover only part of the run.
    """
    out = []
    n_skipped = sum(skipped.values())
    total = accepted + n_skipped
    if total and n_skipped > share * total:
        most = ', '.join(f'{r}: {n}' for r, n in Counter(skipped).most_common(3))
        out.append(f'{n_skipped / total:.1%} of the samples were skipped ({most}); the '
                   'estimates cover only the rest')
    if missing > share * (total + missing):
        out.append(f'{missing} samples ({missing / (total + missing):.1%}) are missing by the '
                   f'stamps (steps over 1.5 x observer.sample_period = {sample_period:g} s): '
                   "lost before the recording, or sample_period is not the drive's period")
    return out


def data_causes(wrapped: int, backwards: int, accepted: int,
                share: float = LOSS_SHARE) -> List[str]:
    """Return what the data did that makes residuals large without a wrong model.

    ``wrapped``: position jumps of an angle reported modulo a turn
    (:func:`~dcmotor_observer.estimation.timing.wraps`); ``backwards``: samples skipped
    for a stamp behind the one before, counted when more than ``share`` of the samples.
    """
    causes = []
    if wrapped:
        causes.append(f'the positions wrap at +-pi {wrapped} times (an angle modulo one turn): '
                      'the observer needs the continuous angle; unwrap it in the driver')
    if backwards > share * (accepted + backwards):
        causes.append(f'{backwards} stamps step back from the one before: they jitter by more '
                      'than the sample period, so the observer steps between wrong times')
    return causes


def disturbance_torque(config) -> float:
    """Return the unmodelled torque [N*m] the bound is reported for.

    observer.disturbance_torque, or 1 % of the motor torque at sensors.typical_current.
    """
    d = config['observer.disturbance_torque']
    if d > 0:
        return d
    s = config.sensors
    tq = config.motor.torque(s.typical_current, s.typical_field_current)
    return 0.01 * abs(tq) if tq else 0.01


def disturbance_report(config, cert: Certificate) -> Dict[str, object]:
    """Return the disturbance bound's fields (velocity errors in rad/s for the torque D)."""
    design = config.design
    D = disturbance_torque(config)
    b = design.disturbance(cert)
    out: Dict[str, object] = {'disturbance_torque [N*m]': D}
    if design.estimate_load:
        out['velocity_error_after_load_step [rad/s]'] = b.step_peak * D
        text = (f'a load step of {D:.3g} N*m: velocity error up to {b.step_peak * D:.3g} rad/s '
                f'(exact peak), decaying at the certified rate {cert.rate:.3g} 1/s; a constant '
                'unmodelled torque leaves no steady error (the load state takes it)')
    else:
        out['steady_velocity_error [rad/s]'] = b.steady * D
        text = (f'a constant unmodelled torque of {D:.3g} N*m: steady velocity error '
                f'{b.steady * D:.3g} rad/s')
    out['certified_velocity_error_bound [rad/s]'] = b.certified * D
    if math.isfinite(b.certified):
        text += (f'; any unmodelled torque |d(t)| <= {D:.3g} N*m'
                 f'{" changing at that rate per second" if design.estimate_load else ""}: '
                 f'velocity error <= {b.certified * D:.3g} rad/s (certified)')
    out['disturbance_bound'] = text
    return out


def noise_report(config) -> Dict[str, object]:
    """Return the noise-predicted steady velocity error and output residuals."""
    p = config.prediction
    out: Dict[str, object] = {'predicted_velocity_noise_std [rad/s]': p.velocity_std}
    for name, v in zip(config.design.system.output_names, p.residual_std):
        out[f'predicted_residual_std.{name}'] = float(v)
    return out


def optimism(state: MonitorState, run_ratio, settings: MonitorSettings) -> Optional[str]:
    """Return the slow check's finding: the predicted errors too low (None: they fit).

    From the residual ratios over the whole run (``run_ratio``, per output) and over the
    consistency window at its highest: by how much the predicted velocity error is too
    low (:meth:`~dcmotor_observer.model.noise.Shares.factor`: which noise sources reach which
    residuals). Above monitor.consistency_ratio the noise model is too optimistic; a
    residual above it that hardly moves the velocity error is still a noise model that
    does not fit that output.
    """
    limit = settings.consistency_ratio
    cases = []
    for ratios, where in ((tuple(run_ratio), 'over the whole run'),
                          (tuple(state.max_window_ratio),
                           f'over {settings.consistency_window:g} s at its highest')):
        if not ratios:
            continue
        factor = settings.shares.factor(ratios) if settings.shares is not None else \
            max(ratios)
        factor = factor if isinstance(factor, float) and math.isfinite(factor) else max(ratios)
        cases.append((factor, max(ratios), ratios, where))
    # the whole run when it says so (the steadier number), else the worst window
    found = [c for c in cases if c[0] > limit or c[1] > limit]
    if not found:
        return None
    factor, top, ratios, where = found[0]
    worst = max(range(len(ratios)), key=lambda j: ratios[j])
    residual = (f'the {settings.output_names[worst]} residual is {ratios[worst]:.3g} x its '
                f'predicted size {where}')
    if factor > limit:
        return (f'predicted velocity error {settings.velocity_std:.3g} rad/s is likely about '
                f'{factor:.2g} x too low: the noise model is too optimistic ({residual}; run '
                'identify on a recording of this joint)')
    if top > limit:
        return (f'the noise model does not fit: {residual} (the predicted velocity error, '
                f'{settings.velocity_std:.3g} rad/s, is little affected: about {factor:.2g} x; '
                'run identify on a recording of this joint)')
    return None


def inconsistency(state: MonitorState, settings: MonitorSettings, estimate_load: bool,
                  causes: Sequence[str] = ()) -> Optional[str]:
    """Return the monitor's finding in words (None: the residuals fit the noise).

    ``causes``: what the data are known to have done (wrapped positions, stamps that
    step back), which then explain the residuals instead of a wrong model.
    """
    if not state.episodes:
        return None
    found = []
    if state.max_ratio > settings.ratio or state.max_bias <= BIAS_Z:
        found.append(f'{state.max_output} residual up to {state.max_ratio:.3g} x its '
                     'noise-predicted value')
    if state.max_bias > BIAS_Z:
        found.append(f'a steady bias of the residuals as from an unmodelled torque of '
                     f'about {state.bias_torque:.3g} N*m ({state.max_bias:.3g} x the spread '
                     'the noise gives it; it leaves a velocity error of about '
                     f'{state.bias_velocity:.3g} rad/s)')
    text = (f'{" and ".join(found)}, above {settings.ratio:g} x for '
            f'{state.inconsistent_time:.3g} s '
            f'({state.episodes} episode{"s" if state.episodes > 1 else ""}'
            + (f', first at t = {state.first_time:.3f} s' if state.first_time is not None else '')
            + ')')
    if causes:
        return f'{text}: {"; ".join(causes)} (the residuals follow from that, not the model)'
    text += ': the model does not fit the measurements'
    if estimate_load:
        text += ('; the load state cannot follow a fast-changing torque (friction at '
                 'reversals?) or the motor data are off: run identify on a recording')
    else:
        if state.implied_torque and state.max_bias <= BIAS_Z:  # else said with the bias
            text += f' (as an unmodelled torque of about {state.implied_torque:.3g} N*m)'
        text += ('; an unmodelled torque? set observer.estimate_load: true, or run identify '
                 'on a recording')
    return text


HOLD_SHARE = 4  # a sample period up to tau / HOLD_SHARE keeps the hold's bend small


def hold_limit(design: ObserverDesign) -> Tuple[float, float, str]:
    """Return (the longest sample period the hold reaches [s], tau [s], tau's name)."""
    tau, name = design.time_constant
    return tau / HOLD_SHARE, tau, name


def spacing(design: ObserverDesign, sample_period: float) -> Optional[str]:
    """Return a warning when sample_period [s] exceeds the hold's reach, else None.

    The certificate covers the error's own decay exactly at any spacing (each step is the
    exact exp(M dt)); between samples the hold takes the outputs as straight lines, which
    a transient of the motor's fastest time constant tau bends away from: beyond
    tau / :data:`HOLD_SHARE` that bend is a disturbance of the estimate the certificate
    does not bound. Measured on series_chiasson_mehta.yaml (tau = Lt/Rt = 0.127 s, so
    tau / 4 = 32 ms), the velocity error against the one at 1 ms: 1.1 x at 20 ms, 1.5 x at
    30 ms, 2.4 x at 50 ms, 9 x at 0.1 s, 32 x at 0.2 s (test_spacing).
    """
    limit, tau, name = hold_limit(design)
    if not sample_period > limit:
        return None
    return (f'observer.sample_period: {sample_period:g} s is longer than {limit:.3g} s, a '
            f"quarter of the motor's time constant {name} = {tau:.3g} s: between samples the "
            'observer takes its inputs as straight lines, and a transient bends away from '
            'them within one sample. That error is outside the certificate (which covers the '
            "error's own decay, exactly, at any spacing) and adds to the velocity error: "
            f'sample every {limit:.3g} s or faster')


def sampled_data(design: ObserverDesign, sample_period: float) -> str:
    """Return what the certificate means for samples ``sample_period`` [s] apart (tune)."""
    limit, tau, name = hold_limit(design)
    where = 'within it' if not sample_period > limit else 'beyond it: see the warning'
    return ("each step is the exact exp((A - GC) dt), so the error's own decay is certified "
            'at any spacing; between samples the inputs are taken as straight lines, which '
            f"holds up to a quarter of the motor's time constant {name} = {tau:.3g} s, "
            f'{limit:.3g} s (observer.sample_period = {sample_period:g} s: {where})')
