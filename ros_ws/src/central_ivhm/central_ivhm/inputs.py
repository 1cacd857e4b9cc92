"""The central estimator's inputs from the health monitors' records: the residual and
signature topics the central node joins, and how their values make up r, s, h and the
offset sensitivities (each monitor's rows, its signed faults' columns). ROS-free.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ivhm_common import bus, monitors

#: The inputs, in the order their values make up r and the rows of s (RESIDUAL_CHANNELS).
RESIDUAL_INPUTS: tuple[bus.Topic, ...] = tuple(t.residual for t in bus.RESIDUAL_MONITOR_TOPICS)
SIGNATURE_INPUTS: tuple[bus.Topic, ...] = tuple(
    t.signature for t in bus.RESIDUAL_MONITOR_TOPICS)
INPUTS = RESIDUAL_INPUTS + SIGNATURE_INPUTS


@dataclass(frozen=True)
class EstimatorInputs:
    """r (..., channels), s (..., channels, faults), h (..., channels, faults, faults),
    the offset sensitivities (..., channels, bus.SENSED_OFFSETS) and the step (...; None
    when no monitor's layout is curved), any leading shape."""

    residual: np.ndarray
    signature: np.ndarray
    curvature: np.ndarray | None
    offsets: np.ndarray
    step_pct: np.ndarray | None


def assemble(samples: Sequence[monitors.Samples],
             records: Sequence[monitors.Monitor] = monitors.RESIDUAL_MONITORS
             ) -> EstimatorInputs:
    """The estimator's inputs from each residual monitor's samples (``records`` order)."""
    lead = samples[0].residual.shape[:-1]
    n_channels, n_faults = len(bus.RESIDUAL_CHANNELS), len(bus.FAULTS)
    signature = np.zeros(lead + (n_channels, n_faults))
    curvature = np.zeros(lead + (n_channels, n_faults, n_faults))
    offsets = np.zeros(lead + (n_channels, len(bus.SENSED_OFFSETS)))
    step_pct = None
    row = 0
    for record, x in zip(records, samples, strict=True):
        rows = slice(row, row + len(record.residual_channels))
        row = rows.stop
        cols = np.array([bus.FAULTS.index(f) for f in record.fault_names])
        signature[..., rows, cols] = x.signature
        if not record.curved:
            continue
        curvature[..., rows, cols[:, None], cols[None, :]] = x.curvature
        offsets[..., rows, [bus.SENSED_OFFSETS.index(o) for o in record.offsets]] = x.offsets
        if step_pct is not None and not np.array_equal(step_pct, x.step_pct):
            raise ValueError(f'{record.name}: signature step {x.step_pct} % is not the other '
                             f'monitors\' {step_pct} %')
        step_pct = x.step_pct
    residual = np.concatenate([x.residual for x in samples], axis=-1)
    return EstimatorInputs(residual, signature, None if step_pct is None else curvature,
                           offsets, step_pct)


def decode(values: Mapping[str, Sequence[float]]) -> EstimatorInputs:
    """The estimator's inputs from one stamp's values of INPUTS (topic name -> values)."""
    return assemble([monitors.decode_signature(t.monitor, values[t.residual.name],
                                               values[t.signature.name])
                     for t in bus.RESIDUAL_MONITOR_TOPICS])
