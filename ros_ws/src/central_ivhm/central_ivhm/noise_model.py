"""The measured residual noise model of each sensor grade (white-noise profile, correlations
between channels and at small lags, bias responses), loaded from ``residual_noise.json``
beside this module (scripts/calibrate_noise.py writes it). ROS-free. ``NOISE_FREE`` is the
paper's noise-free bus. The method and the figures: docs/estimator.md.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ivhm_common import bus, monitors

CALIBRATION_FILE = Path(__file__).with_name('residual_noise.json')
#: Version of the calibration file's layout; a file of another version is refused.
FORMAT_VERSION = 3
#: The grade of a noise-free bus (the paper's case): no calibration.
NOISE_FREE = 'none'


@dataclass(frozen=True, eq=False)
class ResidualNoise:
    """One grade's residual noise at scale 1 (residual units, RESIDUAL_CHANNELS order)."""

    grade: str
    t_s: np.ndarray               # (g,) flight time grid, s
    white_sigma: np.ndarray       # (g, channels) 1-sigma of the white part
    cross_correlation: np.ndarray  # (g, channels, channels) between channels, lag 0
    #: (g, lags, channels, channels): [., l, c, d] = correlation of channel c at sample k
    #: with channel d at sample k - l, l = 1 .., at the time of sample k
    lag_correlation: np.ndarray
    bias_sources: tuple[str, ...]
    bias_response: np.ndarray     # (sources, g, channels) residual per 1-sigma bias
    #: 1-sigma bias (the input channel's unit) of each bus.SENSED_OFFSETS input.
    sensed_bias_sigma: tuple[float, ...]

    def white_at(self, t_s: np.ndarray) -> np.ndarray:
        """(n, channels) white 1-sigma at the stamps (log-linear in time between points)."""
        return np.exp(_interpolate(t_s, self.t_s,
                                   np.log(np.maximum(self.white_sigma, np.finfo(float).tiny))))

    def cross_correlation_at(self, t_s: np.ndarray) -> np.ndarray:
        """(n, channels, channels) correlation between channels at the stamps (linear in
        time between points: a mean of correlation matrices is one)."""
        return _interpolate(t_s, self.t_s, self.cross_correlation)

    def lag_correlation_at(self, t_s: np.ndarray, lag_correlation: np.ndarray) -> np.ndarray:
        """(n, lags, channels, channels) lag correlations given on this model's grid
        (the model's own made stable: whitening.stable_lags) at the stamps, linear in time."""
        return _interpolate(t_s, self.t_s, lag_correlation)

    def bias_at(self, t_s: np.ndarray) -> np.ndarray:
        """(sources, n, channels) residual response to each 1-sigma bias at the stamps."""
        return np.moveaxis(_interpolate(t_s, self.t_s, np.moveaxis(self.bias_response, 1, 0)),
                           0, 1)


def _interpolate(x: np.ndarray, grid: np.ndarray, values: np.ndarray) -> np.ndarray:
    """numpy.interp of every column of ``values`` (grid points first) at once: the same
    arithmetic, held at the end values outside the grid."""
    x = np.asarray(x, dtype=float)
    j = np.clip(np.searchsorted(grid, x, side='right') - 1, 0, len(grid) - 2)
    shape = (-1,) + (1,) * (values.ndim - 1)
    low, high = values[j], values[j + 1]
    slope = (high - low) / (grid[j + 1] - grid[j]).reshape(shape)
    inside = slope * (x - grid[j]).reshape(shape) + low
    result = np.where((x == grid[j]).reshape(shape), low, inside)
    result = np.where((x <= grid[0]).reshape(shape), values[0], result)
    return np.where((x >= grid[-1]).reshape(shape), values[-1], result)


def measured_channels() -> tuple[str, ...]:
    """The residual channels whose noise the calibration measures: those whose record
    declares no white sigma (monitors.Channel.white_sigma)."""
    return tuple(c.name for m in monitors.RESIDUAL_MONITORS for c in m.residual_channels
                 if c.white_sigma is None)


@lru_cache(maxsize=4)
def _read(path: Path) -> dict:
    data = json.loads(Path(path).read_text())
    if data.get('format_version') != FORMAT_VERSION:
        raise ValueError(f'{path}: calibration format {data.get("format_version")!r}, '
                         f'expected {FORMAT_VERSION}: run scripts/calibrate_noise.py')
    measured = list(measured_channels())
    if [c for c in data['channels'] if c in measured] != measured:
        raise ValueError(f'{path}: channels {data["channels"]} do not hold the measured '
                         f'channels {measured}: run scripts/calibrate_noise.py')
    return data


def _with_declared_channels(g: dict, channels: list[str]) -> dict:
    """A grade's arrays over bus.RESIDUAL_CHANNELS: the file's channels as measured, a
    channel whose record declares its white sigma (monitors.Channel.white_sigma) white,
    uncorrelated and free of biases."""
    sigma = {c.name: c.white_sigma for m in monitors.RESIDUAL_MONITORS
             for c in m.residual_channels}
    index = [channels.index(c) if c in channels else -1 for c in bus.RESIDUAL_CHANNELS]
    kept = [i for i in index if i >= 0]
    at = [k for k, i in enumerate(index) if i >= 0]
    n, t = len(index), len(g['t_s'])

    def embed(values, lead: tuple[int, ...], square: bool) -> np.ndarray:
        values = np.asarray(values)
        out = np.zeros(lead + ((n, n) if square else (n,)))
        if square:
            rows, cols = np.ix_(at, at)
            from_rows, from_cols = np.ix_(kept, kept)
            out[..., rows, cols] = values[..., from_rows, from_cols]
        else:
            out[..., at] = values[..., kept]
        return out
    white = embed(g['white_sigma'], (t,), False)
    cross = embed(g['cross_correlation'], (t,), True)
    for k, i in enumerate(index):
        if i < 0:
            white[:, k] = sigma[bus.RESIDUAL_CHANNELS[k]]
            cross[:, k, k] = 1.0
    lags = np.asarray(g['lag_correlation'])
    bias = np.asarray(g['bias_response'])
    return {**g, 'white_sigma': white, 'cross_correlation': cross,
            'lag_correlation': embed(lags, lags.shape[:2], True),
            'bias_response': embed(bias, bias.shape[:2], False)}


def calibrated_grades(path: Path = CALIBRATION_FILE) -> tuple[str, ...]:
    """The grades the calibration file holds, after NOISE_FREE."""
    return (NOISE_FREE, *_read(path)['grades'])


@lru_cache(maxsize=8)
def load_noise_model(grade: str, path: Path = CALIBRATION_FILE) -> ResidualNoise | None:
    """The grade's measured model (one object per grade and file, shared: it is not to be
    modified); None for NOISE_FREE. ValueError for an unknown grade."""
    if grade == NOISE_FREE:
        return None
    data = _read(path)
    grades = data['grades']
    if grade not in grades:
        raise ValueError(f'noise_grade must be one of {calibrated_grades(path)}, not {grade!r}')
    g = grades[grade]
    if tuple(data['channels']) != bus.RESIDUAL_CHANNELS:
        g = _with_declared_channels(g, data['channels'])
    return ResidualNoise(
        grade=grade, t_s=np.array(g['t_s']), white_sigma=np.array(g['white_sigma']),
        cross_correlation=np.array(g['cross_correlation']),
        lag_correlation=np.array(g['lag_correlation']), bias_sources=tuple(g['bias_sources']),
        bias_response=np.array(g['bias_response']),
        sensed_bias_sigma=tuple(g['sensed_bias_sigma'][o] for o in bus.SENSED_OFFSETS))
