"""``--estimator KEY=VALUE`` of ``run``, ``replay`` and ``campaign``: central-node estimator
parameters (:func:`central_ivhm.modes.estimator_parameters`), each read as its default's
type and checked by building the estimator they describe (docs/command_line.md)."""
from __future__ import annotations

import math

from central_ivhm.modes import estimator_from_parameters, estimator_parameters


class EstimatorOptionError(ValueError):
    """A bad ``--estimator`` option; the message (one line) names it."""


def _number(key: str, text: str, kind: type) -> int | float:
    try:
        value = kind(text)
    except ValueError:
        raise EstimatorOptionError(
            f'--estimator {key}: expected {"an integer" if kind is int else "a number"}, '
            f'got {text!r}') from None
    if not math.isfinite(value):
        raise EstimatorOptionError(f'--estimator {key}: expected a finite number, got {text!r}')
    return value


def _value(key: str, text: str, default: object) -> object:
    """``text`` read as the type of ``default``."""
    if isinstance(default, list):
        return [_number(key, part.strip(), float) for part in text.split(',')]
    if isinstance(default, bool):
        if text.lower() not in ('true', 'false'):
            raise EstimatorOptionError(f'--estimator {key}: expected true or false, got {text!r}')
        return text.lower() == 'true'
    if isinstance(default, (int, float)):
        return _number(key, text, type(default))
    return text


def parse_estimator_options(pairs: list[str]) -> dict:
    """The central-node parameters that ``KEY=VALUE`` pairs set (a later pair wins);
    EstimatorOptionError for a malformed pair, an unknown key or a bad value."""
    defaults = estimator_parameters()
    options: dict[str, object] = {}
    for pair in pairs:
        key, sep, text = pair.partition('=')
        key = key.strip()
        if not sep or not key:
            raise EstimatorOptionError(f'--estimator {pair!r}: expected KEY=VALUE')
        if key not in defaults:
            raise EstimatorOptionError(f'--estimator {key}: unknown (known: '
                                       f'{", ".join(defaults)})')
        options[key] = _value(key, text.strip(), defaults[key])
    try:
        estimator_from_parameters(options)
    except (TypeError, ValueError) as bad:
        raise EstimatorOptionError(f'--estimator: {bad}') from None
    return options
