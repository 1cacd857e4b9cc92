"""Central fault estimation: the paper's receding-horizon schedule over the window GLS
(:mod:`central_ivhm.gls`) of the whitened residuals (:mod:`central_ivhm.whitening`), with
the change model of a fault onset inside a window (:mod:`central_ivhm.change`), the
sequential change test between the updates, the hold of faults a window cannot see and
the Cramer-Rao bound. ROS-free. Design and measurements: docs/estimator.md.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from central_ivhm.anomaly import FALSE_ALARM_PER_FLIGHT as ANOMALY_FALSE_ALARM_PER_FLIGHT
from central_ivhm.anomaly import AnomalyLatch, AnomalyTest, judge_offset, judge_window
from central_ivhm.change import (ChangeDecision, ChangeScan, ChangeThresholds, Hypothesis,
                                 after_change, change_model, decide, offset_model,
                                 scan_changes, single_change_probability)
from central_ivhm.gls import (OBSERVABILITY_RATIO, WindowEstimate, WindowModel, WindowSystem,
                              estimate_model, estimate_window)
from central_ivhm.noise_model import NOISE_FREE, load_noise_model
from central_ivhm.sample_window import SampleWindow
from central_ivhm.whitening import (noise_variance, whitened_window,
                                    window_noise_variance)
from ivhm_common import bus, monitors

#: Expected fault intensities F (percent), eq. (3.27): the prior sigma of each fault
#: (bus.FAULTS order), from the faults' records.
FAULT_SIGMA_PRIOR: tuple[float, ...] = tuple(f.prior_sigma_pct for f in monitors.FAULTS)
#: The relative error of the residual model per channel (RESIDUAL_CHANNELS order), from
#: the monitors' records (docs/estimator.md).
MODEL_ERROR_FRACTION: tuple[float, ...] = tuple(
    c.model_error_fraction for m in monitors.RESIDUAL_MONITORS for c in m.residual_channels)
#: The size of a change each fault's ``seen_until`` is for (percent): its WARN threshold.
DETECTED_CHANGE_PCT: tuple[float, ...] = tuple(f.warn_pct for f in monitors.FAULTS)
#: The alert levels that are alarms.
ALARM_LEVELS = frozenset({'WARN', 'ERROR'})


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the receding-horizon estimator (the central node's parameters)."""

    window_samples: int = 250          # N: 25 s at 0.1 s, as in the paper
    update_period_s: float = 10.0      # the paper's "staircase" step
    fault_sigma_prior: tuple[float, ...] = FAULT_SIGMA_PRIOR  # F, percent
    v_model: str = 'channel_scaled'
    residual_noise_fraction: float = 1e-5  # residual noise sigma / channel full scale
    #: Per channel (RESIDUAL_CHANNELS order): the relative linearisation error of the model,
    #: |r(f) - r(0) - S f| / |r(f) - r(0)|; the model-error floor of V (docs/estimator.md).
    model_error_fraction: tuple[float, ...] = MODEL_ERROR_FRACTION
    #: Posterior / prior sigma above which a fault is not observable in the window.
    observability_ratio: float = OBSERVABILITY_RATIO
    #: The sensor grade of the bus (a grade of the noise calibration, or NOISE_FREE for a
    #: noise-free bus: then V's noise part is the noise floor above) and the multiplier of
    #: its sigmas.
    noise_grade: str = NOISE_FREE
    noise_scale: float = 1.0
    #: A held (carried-forward) fault's variance grows by its prior variance F^2 in this time
    #: (s): a random walk of rate F^2 / hold_random_walk_s. math.inf: no growth.
    hold_random_walk_s: float = 300.0
    #: The change model (docs/estimator.md): a window whose data reject constant faults is
    #: fitted with a change at an estimated onset, tested every ``change_test_period_s``
    #: between the updates too; at most ``change_false_alarm_per_flight`` changes accepted
    #: on a vehicle with constant faults over a flight of ``design_flight_s``, and at most
    #: ``misisolation_probability`` that an alarm names one fault another explains as well.
    change_detection: bool = True
    change_test_period_s: float = 2.0
    #: The change tests begin once the first window holds this many samples, before it is
    #: full (the scheduled updates wait for a full window, as in the paper): a fault whose
    #: onset falls in the first window's seconds is alarmed when its data show it.
    filling_test_samples: int = 50
    change_false_alarm_per_flight: float = 1e-3
    misisolation_probability: float = 1e-3
    design_flight_s: float = 400.0
    #: With the change model, a fault is observable at an update only if the window's last
    #: ``recent_s`` seconds alone would see a step of it (posterior sigma <= the
    #: observability ratio x F): else the window's estimate is of its earlier samples and
    #: says nothing of the fault now, which may have changed unseen. A window no longer than
    #: that is all recent; a fault whose change the window fitted is seen after its onset.
    recent_s: float = 10.0
    #: Per fault (percent): the change size of an update's ``seen_until``.
    detected_change_pct: tuple[float, ...] = DETECTED_CHANGE_PCT
    #: The unmodeled-anomaly test (central_ivhm.anomaly): its per-flight false-alarm
    #: probability, and whether an alarmed anomaly is held to the end of the flight.
    anomaly_false_alarm_per_flight: float = ANOMALY_FALSE_ALARM_PER_FLIGHT
    anomaly_hold: bool = True

    def __post_init__(self):
        if self.window_samples < 1:
            raise ValueError(f'window_samples must be >= 1, not {self.window_samples}')
        if not self.update_period_s > 0.0:
            raise ValueError(f'update_period_s must be > 0, not {self.update_period_s}')
        if len(self.fault_sigma_prior) != len(bus.FAULTS) or not all(
                math.isfinite(F) and F > 0.0 for F in self.fault_sigma_prior):
            raise ValueError(f'fault_sigma_prior must be {len(bus.FAULTS)} finite values > 0 '
                             f'(percent), not {self.fault_sigma_prior}')
        if not 0.0 < self.observability_ratio <= 1.0:
            raise ValueError(
                f'observability_ratio must be in (0, 1], not {self.observability_ratio}')
        if len(self.model_error_fraction) != len(bus.RESIDUAL_CHANNELS) or not all(
                math.isfinite(e) and e >= 0.0 for e in self.model_error_fraction):
            raise ValueError(f'model_error_fraction must be {len(bus.RESIDUAL_CHANNELS)} finite '
                             f'values >= 0, not {self.model_error_fraction}')
        if len(self.detected_change_pct) != len(self.fault_sigma_prior) or not all(
                math.isfinite(d) and d > 0.0 for d in self.detected_change_pct):
            raise ValueError(f'detected_change_pct must be {len(self.fault_sigma_prior)} finite '
                             f'values > 0 (percent), not {self.detected_change_pct}')
        if self.filling_test_samples < 3:
            raise ValueError(f'filling_test_samples must be >= 3, not {self.filling_test_samples}')
        if not self.change_test_period_s > 0.0:
            raise ValueError(f'change_test_period_s must be > 0, not {self.change_test_period_s}')
        for name in ('change_false_alarm_per_flight', 'misisolation_probability'):
            if not 0.0 < getattr(self, name) < 1.0:
                raise ValueError(f'{name} must be in (0, 1), not {getattr(self, name)}')
        if not self.recent_s > 0.0:
            raise ValueError(f'recent_s must be > 0, not {self.recent_s}')
        if not self.design_flight_s > 0.0:
            raise ValueError(f'design_flight_s must be > 0, not {self.design_flight_s}')
        if not self.hold_random_walk_s > 0.0:
            raise ValueError(f'hold_random_walk_s must be > 0, not {self.hold_random_walk_s}')
        if not 0.0 < self.anomaly_false_alarm_per_flight < 1.0:
            raise ValueError(f'anomaly_false_alarm_per_flight must be in (0, 1), not '
                             f'{self.anomaly_false_alarm_per_flight}')
        noise_variance(self.v_model, self.residual_noise_fraction)  # validates both
        if not (math.isfinite(self.noise_scale) and self.noise_scale > 0.0):
            raise ValueError(f'noise_scale must be finite and > 0, not {self.noise_scale}')
        load_noise_model(self.noise_grade)  # validates the grade

    @property
    def tests_per_flight(self) -> int:
        """The change and anomaly tests of a design flight (the Bonferroni count)."""
        return math.ceil(self.design_flight_s / self.change_test_period_s)

    @property
    def filling_tests(self) -> int:
        """The change tests of the first window while it fills (before the first update)."""
        if not self.change_detection:
            return 0
        period_samples = max(1, round(self.change_test_period_s / bus.SAMPLE_INTERVAL_S))
        return max(0, math.ceil((self.window_samples - self.filling_test_samples)
                                / period_samples))

    @property
    def n_faults(self) -> int:
        return len(self.fault_sigma_prior)

    @property
    def n_channels(self) -> int:
        return len(self.model_error_fraction)

    @property
    def single_change_probability(self) -> float:
        """alpha of one fault's change at one candidate onset in one change test."""
        return single_change_probability(self.change_false_alarm_per_flight,
                                         self.tests_per_flight, self.window_samples - 1,
                                         self.n_faults)


@dataclass(frozen=True)
class Update:
    """One receding-horizon estimate (dicts keyed by fault name, percent)."""

    t: float                          # s, end of the window: stamp of its last sample
    window: tuple[float, float]       # s, stamps of the first and the last sample
    estimate: dict[str, float]
    sigma: dict[str, float]
    observable: dict[str, bool]
    condition_number: float           # cond(A), the whitened, prior-scaled signatures
    condition_number_raw: float       # cond(S)
    n_samples: int
    #: Per fault: None when the estimate and sigma come from this window's data; else the
    #: window end (s) of the update whose estimate is carried forward (``observable`` is
    #: then False and sigma is that update's, grown by the hold random walk). Missing key:
    #: None.
    held_from: dict[str, float | None] = field(default_factory=dict)
    #: Per fault: the Cramer-Rao bound (percent) of this window, the posterior sigma from
    #: the sensor noise alone (no model-error floor, no hold): what no estimator can beat.
    crlb: dict[str, float] = field(default_factory=dict)
    #: The window's whitened fit residual per degree of freedom, chi^2 / dof: about 1
    #: (below where the noise model is cautious) when the window saw one constant fault
    #: vector; far above when the faults changed within it (an onset, a ramp), where the
    #: estimate mixes before and after.
    fit_ratio: float = math.nan
    #: 'scheduled' (the receding-horizon updates, every update_period_s) or 'alarm' (a
    #: change accepted between them, published at once).
    kind: str = 'scheduled'
    #: The faults whose change inside the window is fitted ((): no change; the estimate is
    #: then the window's constant fault vector, else the vector after the change), the
    #: onset tau (s) and its sigma (NaN without a change).
    changed: tuple[str, ...] = ()
    change_shape: str = ''             # 'step' or 'ramp' (change.SHAPES); '' for none
    onset_s: float = math.nan
    onset_sigma_s: float = math.nan
    #: The faults an alarm may name, best first: one, or those the window cannot tell
    #: apart (an ambiguity group); () where each fault's alert stands alone.
    isolation: tuple[str, ...] = ()
    #: The measured noise level in units of the stated one, from the fit (at least 1): the
    #: sigmas are widened by its square root.
    noise_ratio: float = 1.0
    #: The unmodeled-anomaly decision on the window's fit residual (central_ivhm.anomaly):
    #: its level (OK, WARN, ERROR), the residual channels not explained, log10 of the
    #: window's tail probability, and the update time (s) of the flight's first anomaly
    #: alarm (held since; None: none so far).
    anomaly_level: str = 'OK'
    anomaly_channels: tuple[str, ...] = ()
    anomaly_log10_p: float = 0.0
    anomaly_since: float | None = None
    #: Per observable fault: the stamp (s) of the latest sample from which on a change of
    #: its detected_change_pct would have shown in this window (the change test's statistic
    #: expected at its threshold); the estimate holds up to it, a change since may not yet
    #: be seen. None where the fault is not observable; the update time without change
    #: tests. Missing key: None.
    seen_until: dict[str, float | None] = field(default_factory=dict)

    def fault_update_values(self, levels: Mapping[str, str]) -> list[float]:
        """The values of bus.FAULT_UPDATE_CHANNELS of this update with its alert levels."""
        return bus.encode_fault_update(
            self.window, self.n_samples, self.condition_number, self.condition_number_raw,
            self.fit_ratio, self.observable, self.held_from, levels, self.crlb,
            self.anomaly_channels, self.anomaly_since,
            kind=self.kind, changed=self.changed, change_shape=self.change_shape,
            onset_s=self.onset_s, onset_sigma_s=self.onset_sigma_s, isolation=self.isolation,
            noise_ratio=self.noise_ratio, seen_until=self.seen_until)

    @property
    def change(self) -> str:
        """The hypothesis the window took: 'none', the one fault that changed, or 'several'."""
        if not self.changed:
            return 'none'
        return self.changed[0] if len(self.changed) == 1 else 'several'


#: The alert level of each fault of an update.
AlertLevels = Callable[[Update], Mapping[str, str]]


@dataclass(frozen=True)
class WindowFit:
    """One window fitted under the hypothesis its data accept (FAULTS order, percent)."""

    model: WindowModel            # the window's no-change model
    no_change: WindowEstimate     # its constant-fault estimate
    system: WindowSystem          # the accepted model linearised at its estimate
    estimate: np.ndarray          # the faults now: after the change, if any
    covariance: np.ndarray
    observable: np.ndarray
    fit_ratio: float              # the accepted model's chi^2 / dof
    decision: ChangeDecision | None
    residual: np.ndarray          # the accepted model's whitened fit residual
    scan: ChangeScan | None = None   # the window's change scan (None without change tests)
    #: The accepted hypothesis when it is a sensor-offset step (``decision`` is then None:
    #: no fault changed): an anomaly, or a window that cannot tell it from a fault change.
    offset: ChangeDecision | None = None


class RecedingHorizonEstimator:
    """Fed one sample at a time; every ``update_period_s`` it estimates the faults from the
    ``window_samples`` most recent samples, and carries forward the last estimate of a fault
    the window cannot observe; between the updates it tests the window for a change every
    ``change_test_period_s`` and returns an alarm update when an accepted change alters the
    alerts (docs/estimator.md: the schedule, the hold and the change model).

    ``alert_levels``: the alert level of each fault of an update (the central node's
    thresholds); by default those of :mod:`central_ivhm.alerts`."""

    def __init__(self, config: EstimatorConfig = EstimatorConfig(),
                 alert_levels: AlertLevels | None = None):
        self.config = config
        n_faults, n_channels = config.n_faults, config.n_channels
        self._samples = SampleWindow(config.window_samples, n_channels,
                                     n_faults + n_faults * n_faults, len(bus.SENSED_OFFSETS))
        self._noise_floor = noise_variance(config.v_model, config.residual_noise_fraction)
        self._noise_model = load_noise_model(config.noise_grade)
        self._R = np.square(config.fault_sigma_prior)
        self._thresholds = ChangeThresholds.design(
            config.change_false_alarm_per_flight, config.tests_per_flight,
            config.window_samples - 1, n_faults, config.misisolation_probability,
            n_channels, config.anomaly_false_alarm_per_flight)
        #: The prior variance of a sensor offset's step per residual channel (residual
        #: unit^2): the channel's full scale, so that only the data judge it.
        self._offset_prior = np.square([bus.RESIDUAL_SCALE[c] for c in bus.RESIDUAL_CHANNELS])
        if alert_levels is None:
            from central_ivhm.alerts import update_levels as alert_levels
        self._alert_levels = alert_levels
        self._next_update_s: float | None = None
        self._next_test_s: float | None = None
        #: The alert levels of the last update returned.
        self._levels: Mapping[str, str] = {}
        #: Per fault index: (window end, estimate, sigma) of its last observable published
        #: update.
        self._last_observed: dict[int, tuple[float, float, float]] = {}
        #: The last update's window fit.
        self.last_fit: WindowFit | None = None
        #: Where the next window's no-change Gauss-Newton starts, and the change the last
        #: window fitted (a candidate of the next).
        self._start: np.ndarray | None = None
        self._last_decision: ChangeDecision | None = None
        self._anomaly = AnomalyLatch()

    @property
    def last_system(self) -> WindowSystem | None:
        """The last update's accepted window model as its estimate linearised it."""
        return None if self.last_fit is None else self.last_fit.system

    def add(self, stamp_s: float, residual, signature, curvature=None,
            signature_step_pct: float | None = None, offsets=None) -> Update | None:
        """Add the sample at ``stamp_s`` (s, increasing): residual r (channels,), signature
        block s (channels x faults; rows RESIDUAL_CHANNELS, columns FAULTS), and optionally
        the curvature h (channel, fault, fault) of the health monitors' copies at
        ``signature_step_pct`` d (then the residual model is second order: with s the
        forward differences over the copies, r(f) = r + (s - d h_jj / 2) f + f^T h f / 2)
        and the offset sensitivities (channels x len(bus.SENSED_OFFSETS); without them a noise
        model's sensed biases are left out). Returns an Update when one is due, or when a
        change test between updates raises an alarm."""
        n_channels, n_faults = self.config.n_channels, self.config.n_faults
        r = np.asarray(residual, dtype=float).reshape(n_channels)
        s = np.asarray(signature, dtype=float).reshape(n_channels, n_faults)
        h = np.zeros((n_channels, n_faults, n_faults))
        if curvature is not None:
            if signature_step_pct is None:
                raise ValueError('a curvature needs the signature step it was taken at')
            h = np.asarray(curvature, dtype=float).reshape(n_channels, n_faults, n_faults)
            s = s - 0.5 * signature_step_pct * np.diagonal(h, axis1=1, axis2=2)
        o = (None if offsets is None else
             np.asarray(offsets, dtype=float).reshape(n_channels, len(bus.SENSED_OFFSETS)))
        if not (math.isfinite(stamp_s) and np.isfinite(r).all() and np.isfinite(s).all()
                and np.isfinite(h).all() and (o is None or np.isfinite(o).all())):
            raise ValueError(f'non-finite sample at stamp {stamp_s}')
        last = self._samples.last_stamp
        if last is not None and stamp_s <= last:
            raise ValueError(f'stamp {stamp_s} s does not follow {last} s')
        self._samples.append(stamp_s, r, np.concatenate([s, h.reshape(n_channels, -1)], axis=1),
                             o)
        filling = len(self._samples) < self.config.window_samples
        if filling and len(self._samples) < self.config.filling_test_samples:
            return None
        if self._next_test_s is None:
            self._next_test_s = stamp_s
        if self._next_update_s is None and not filling:
            self._next_update_s = stamp_s
        if not filling and stamp_s >= self._next_update_s - bus.STAMP_TOLERANCE_S:
            self._next_update_s = _next_time(self._next_update_s, stamp_s,
                                             self.config.update_period_s)
            self._next_test_s = _next_time(stamp_s, stamp_s, self.config.change_test_period_s)
            return self._publish(self._update('scheduled'))
        if not (self.config.change_detection
                and stamp_s >= self._next_test_s - bus.STAMP_TOLERANCE_S):
            return None
        self._next_test_s = _next_time(self._next_test_s, stamp_s,
                                       self.config.change_test_period_s)
        fit = self._fit()
        # A filling window's constant faults are judged too: a fault there since lift-off
        # has no change to accept, and would otherwise wait for the first full window.
        if not filling and fit.decision is None and self._fit_anomaly(fit).level == 'OK':
            return None
        alarm = self._update('alarm', fit)
        levels = self._alert_levels(alarm)
        if dict(levels) == dict(self._levels) or not ALARM_LEVELS & set(levels.values()):
            return None
        return self._publish(alarm, levels)

    def _publish(self, update: Update, levels: Mapping[str, str] | None = None) -> Update:
        self._levels = self._alert_levels(update) if levels is None else levels
        # A held estimate comes from an update that was published: its held_from is one.
        for j, fault in enumerate(bus.FAULTS):
            if update.observable[fault]:
                self._last_observed[j] = (update.t, update.estimate[fault], update.sigma[fault])
        return update

    def window_model(self, model_error: bool = True) -> WindowModel:
        """The current window's residual model, whitened (unit white noise): the hook
        through which another estimator (:mod:`central_ivhm.persistent`) reuses the
        window's noise model. ``model_error`` False: the sensor noise alone (the bound)."""
        stamps, residuals, columns, offsets = self._samples.arrays()
        floor = (window_noise_variance(residuals, 0.0, self.config.model_error_fraction)
                 if model_error else np.zeros(self.config.n_channels))
        Y, K, whitening = whitened_window(
            residuals, columns, stamps, self._noise_model, self.config.noise_scale,
            self._noise_floor, floor, offsets)
        n = self.config.n_faults
        return WindowModel(stamps, Y, K[:, :n], K[:, n:].reshape(len(Y), n, n),
                           whitening, columns.reshape(len(Y), -1))

    def _fit(self) -> WindowFit:
        """The window fitted with constant faults, or with the change its data accept."""
        model = self.window_model()
        ratio = self.config.observability_ratio
        n_faults = self.config.n_faults
        # Gauss-Newton from the previous window's solution: consecutive windows share most
        # of their samples.
        result, system = estimate_model(model, self._R, ratio, self._start)
        self._start = result.map_estimate
        fit = system.Y + system.S @ result.map_estimate
        chi2_none = float(fit @ fit)
        no_change = WindowFit(model, result, system, result.map_estimate, result.covariance,
                              result.observable, _chi2_per_dof(fit, n_faults), None, fit)
        if not (self.config.change_detection and len(model.stamps) > 2):
            self._last_decision = None
            return no_change
        fits: dict[Hypothesis, tuple[WindowEstimate, WindowSystem]] = {}
        # Gauss-Newton of a change model starts where the last one of the same faults
        # ended (the breaks of neighbouring hypotheses differ by a few samples).
        starts: dict[tuple[int, ...], np.ndarray] = {}

        def refit(h: Hypothesis) -> tuple[float, float, float]:
            key = h.changed if h.offset is None else ('offset', h.offset)
            if h.offset is None:
                window, prior = (change_model(model, h.first, h.changed, h.shape, h.end),
                                 _prior(self._R, h.changed))
                T = after_change(h.changed, n_faults)[h.changed[0]]
            else:
                window, prior = (offset_model(model, h.first, h.offset),
                                 np.append(self._R, self._offset_prior[h.offset]))
                T = np.eye(n_faults + 1)[n_faults]
            fits[h] = after, after_system = estimate_model(window, prior, ratio, starts.get(key),
                                                           condition=False)
            starts[key] = after.map_estimate
            e = after_system.Y + after_system.S @ after.map_estimate
            return (chi2_none - float(e @ e), _chi2_per_dof(e, len(prior)),
                    float(T @ after.map_estimate / math.sqrt(T @ after.covariance @ T)))

        previous = (None if self._last_decision is None
                    else self._last_decision.in_window(model.stamps))
        scan = scan_changes(system, result.map_estimate, self._R, model.whitening,
                            self.config.n_channels, offsets=True)
        decision = decide(scan, self._thresholds, model.stamps, refit,
                          () if previous is None else (previous,))
        self._last_decision = decision
        if decision is None:
            return replace(no_change, scan=scan)
        after, after_system = fits[Hypothesis(decision.changed, decision.shape,
                                              decision.first, decision.end, decision.offset)]
        if decision.offset is not None:
            # No fault changed: the faults are the constant ones of the offset model, whose
            # system in the faults alone holds the offset at its estimate.
            covariance = after.covariance[:n_faults, :n_faults]
            e = after_system.Y + after_system.S @ after.map_estimate
            faults_system = WindowSystem(
                model.stamps, after_system.Y + after_system.S[:, n_faults:]
                @ after.map_estimate[n_faults:], after_system.S[:, :n_faults], after_system.V,
                after_system.about[:n_faults])
            return WindowFit(model, result, faults_system, after.map_estimate[:n_faults],
                             covariance, np.sqrt(np.diag(covariance)) <= ratio * np.sqrt(self._R),
                             _chi2_per_dof(e, n_faults + 1), None, e, scan, decision)
        T = after_change(decision.changed, n_faults)
        covariance = T @ after.covariance @ T.T
        e = after_system.Y + after_system.S @ after.map_estimate
        return WindowFit(model, result, after_system, T @ after.map_estimate, covariance,
                         np.sqrt(np.diag(covariance)) <= ratio * np.sqrt(self._R),
                         _chi2_per_dof(e, n_faults + len(decision.changed)), decision, e, scan)

    def _judge_anomaly(self, residual: np.ndarray, n_fitted: int,
                       chi2_at_no_fault: float) -> AnomalyTest:
        """The anomaly test of a window's fit residual after ``n_fitted`` parameters, at
        every change test of a flight."""
        return judge_window(
            residual, n_fitted, false_alarm_per_flight=self.config.anomaly_false_alarm_per_flight,
            tests_per_flight=self.config.tests_per_flight,
            explained_chi2=chi2_at_no_fault - float(residual @ residual))

    def _fit_anomaly(self, fit: WindowFit) -> AnomalyTest:
        """The anomaly test of a window's accepted fit: a sensor-offset step accepted as
        an anomaly names its channel; otherwise the test of the fit residual."""
        if fit.offset is not None and fit.offset.anomaly:
            return judge_offset(fit.offset.statistic, bus.RESIDUAL_CHANNELS[fit.offset.offset],
                                single_change_probability(
                                    self.config.anomaly_false_alarm_per_flight,
                                    self.config.tests_per_flight,
                                    self.config.window_samples - 1, self.config.n_channels))
        return self._judge_anomaly(
            fit.residual,
            self.config.n_faults + (1 if fit.offset is not None else 0 if fit.decision is None
                                    else len(fit.decision.changed)),
            float(fit.model.Y @ fit.model.Y))

    def _update(self, kind: str, fit: WindowFit | None = None) -> Update:
        fit = self._fit() if fit is None else fit
        self.last_fit = fit
        model, result, decision = fit.model, fit.no_change, fit.decision
        stamps = model.stamps.tolist()
        # The bound: the accepted model with the sensor noise alone, where the fit is.
        changed = () if decision is None else decision.changed
        bound_model = self.window_model(model_error=False)
        if changed:
            bound_model = change_model(bound_model, decision.first, changed, decision.shape,
                                       decision.end)
        bound_system = bound_model.linearised(fit.system.about)
        bound = estimate_window(bound_system.Y, bound_system.S, bound_system.V,
                                _prior(self._R, changed), self.config.observability_ratio)
        T = after_change(changed, self.config.n_faults)
        crlb = np.sqrt(np.diag(T @ bound.covariance @ T.T))
        noise_ratio = max(1.0, fit.fit_ratio)
        t = stamps[-1]
        # The anomaly test judges what the accepted model leaves unexplained.
        anomaly = self._fit_anomaly(fit)
        if self.config.anomaly_hold:
            anomaly = self._anomaly.judge(t, anomaly)
        observable = fit.observable.copy()
        if fit.scan is not None and t - self.config.recent_s > stamps[0]:
            recent = int(np.searchsorted(model.stamps, t - self.config.recent_s))
            seen_now = (fit.scan.step_variance[recent] * noise_ratio
                        <= self.config.observability_ratio ** 2 * self._R)
            # A fitted change's value after it is from the samples after its onset.
            seen_now[list(changed)] = True
            observable &= seen_now
        estimate = np.where(observable, fit.estimate, 0.0).tolist()
        sigma = (np.sqrt(np.diag(fit.covariance) * noise_ratio)).tolist()
        seen_until = self._seen_until(fit, noise_ratio, observable)
        held_from: list[float | None] = [None] * self.config.n_faults
        for j in range(self.config.n_faults):
            if observable[j]:
                continue
            if j in self._last_observed:
                t_held, estimate[j], sigma_held = self._last_observed[j]
                held_from[j] = t_held
                sigma[j] = math.sqrt(sigma_held ** 2 + self._R[j] * (t - t_held)
                                     / self.config.hold_random_walk_s)
            elif fit.observable[j]:   # seen in the window, never now: nothing known now
                sigma[j] = math.sqrt(self._R[j])
        names = bus.FAULTS
        return Update(
            t=t,
            window=(stamps[0], t),
            estimate=dict(zip(names, estimate)),
            sigma=dict(zip(names, sigma)),
            observable=dict(zip(names, observable.tolist())),
            condition_number=result.condition_number,
            condition_number_raw=result.condition_number_raw,
            n_samples=len(stamps),
            held_from=dict(zip(names, held_from)),
            crlb=dict(zip(names, crlb.tolist())),
            fit_ratio=fit.fit_ratio,
            kind=kind,
            changed=() if decision is None else tuple(names[j] for j in decision.changed),
            change_shape='' if decision is None else decision.shape,
            onset_s=math.nan if decision is None else decision.onset_s,
            onset_sigma_s=math.nan if decision is None else decision.onset_sigma_s,
            isolation=() if decision is None else tuple(names[j] for j in decision.isolation),
            noise_ratio=noise_ratio,
            anomaly_level=anomaly.level,
            anomaly_channels=anomaly.channels,
            anomaly_log10_p=anomaly.log10_p,
            anomaly_since=self._anomaly.since_s,
            seen_until=dict(zip(names, seen_until)),
        )

    def _seen_until(self, fit: WindowFit, noise_ratio: float, observable: np.ndarray
                    ) -> list[float | None]:
        """Per fault: the stamp of the latest sample of the window from which on a step of
        its detected_change_pct has an expected change statistic (size^2 / step variance)
        at least the single-change threshold (the window's first stamp if none has), and at
        least, for a fault whose change is fitted, the first sample of the value after it:
        after the step's break, after the end of a ramp that ended, the window's last for a
        ramp rising."""
        stamps = fit.model.stamps
        if fit.scan is None:
            return [float(stamps[-1]) if seen else None for seen in observable]
        size = np.square(self.config.detected_change_pct)
        with np.errstate(divide='ignore'):
            shown = size / (fit.scan.step_variance[1:] * noise_ratio) >= self._thresholds.single
        seen_until = []
        for j in range(self.config.n_faults):
            firsts = np.flatnonzero(shown[:, j])
            seen_until.append(float(stamps[1 + firsts[-1]]) if len(firsts) else float(stamps[0]))
        decision = fit.decision
        if decision is not None:
            after = {'ramp': len(stamps) - 1, 'ramp_between': decision.end}.get(
                decision.shape, decision.first)
            for j in decision.changed:
                seen_until[j] = max(seen_until[j], float(stamps[after]))
        return [seen if visible else None for seen, visible in zip(seen_until, observable)]


def _next_time(scheduled_s: float, stamp_s: float, period_s: float) -> float:
    """The first time of the grid scheduled_s + k period_s after ``stamp_s``."""
    return scheduled_s + period_s * (
        math.floor((stamp_s - scheduled_s + bus.STAMP_TOLERANCE_S) / period_s) + 1)


def _prior(R: np.ndarray, changed: tuple[int, ...]) -> np.ndarray:
    """The prior variances of a window model's parameters: the faults', then those of the
    ``changed`` faults for their change."""
    return np.concatenate([R, R[list(changed)]])


def _chi2_per_dof(fit: np.ndarray, parameters: int) -> float:
    return float(fit @ fit) / max(len(fit) - parameters, 1)
