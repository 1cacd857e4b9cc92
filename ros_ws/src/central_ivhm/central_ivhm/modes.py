"""The estimator modes (``window``, the default; ``persistent``, ``monotone``) and their
settings as one flat set of named parameters: what the central node declares,
``--estimator KEY=VALUE`` sets and the offline pipeline takes, so that distributed and
offline runs build the same estimator. ROS-free. docs/persistent_estimation.md.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields

from central_ivhm.estimator import AlertLevels, EstimatorConfig, RecedingHorizonEstimator
from central_ivhm.persistent import PersistentConfig, PersistentEstimator

#: The estimator modes: the paper's window GLS, and the two persistent ones.
MODES: tuple[str, ...] = ('window', 'persistent', 'monotone')
DEFAULT_MODE = 'window'
_CONFIGS = (EstimatorConfig, PersistentConfig)


def estimator_parameters() -> dict[str, object]:
    """Every estimator setting by parameter name, with its default (tuples as lists)."""
    parameters: dict[str, object] = {'mode': DEFAULT_MODE}
    for config in (cls() for cls in _CONFIGS):
        for item in fields(config):
            value = getattr(config, item.name)
            parameters[item.name] = list(value) if isinstance(value, tuple) else value
    return parameters


def make_estimator(mode: str = DEFAULT_MODE, config: EstimatorConfig = EstimatorConfig(),
                   persistent: PersistentConfig = PersistentConfig(),
                   alert_levels: AlertLevels | None = None) -> RecedingHorizonEstimator:
    """The estimator of a mode (one of MODES); ``alert_levels`` as RecedingHorizonEstimator
    takes it."""
    if mode == 'window':
        return RecedingHorizonEstimator(config, alert_levels)
    if mode in ('persistent', 'monotone'):
        return PersistentEstimator(config, persistent, monotone=mode == 'monotone',
                                   alert_levels=alert_levels)
    raise ValueError(f'mode must be one of {", ".join(MODES)}, not {mode!r}')


def estimator_from_parameters(parameters: Mapping[str, object],
                              alert_levels: AlertLevels | None = None
                              ) -> RecedingHorizonEstimator:
    """The estimator the parameters describe (missing ones at their defaults); ValueError
    naming an unknown or bad one."""
    unknown = sorted(set(parameters) - set(estimator_parameters()))
    if unknown:
        raise ValueError(f'unknown estimator parameter {unknown[0]!r}')
    configs = []
    for cls in _CONFIGS:
        defaults = cls()
        # Array parameters arrive as lists (or rclpy's array.array): the fields are tuples.
        configs.append(cls(**{
            item.name: (tuple(parameters[item.name])
                        if isinstance(getattr(defaults, item.name), tuple)
                        else parameters[item.name])
            for item in fields(cls) if item.name in parameters}))
    return make_estimator(str(parameters.get('mode', DEFAULT_MODE)), *configs,
                          alert_levels=alert_levels)
