#!/usr/bin/env python3
"""Regenerate the residual noise calibration the central node loads
(ros_ws/src/central_ivhm/central_ivhm/residual_noise.json) from seeded nominal flights of
every sensor grade. Run it after any change to the sensor model, the trajectory or the
health monitors' models; tests/unit/test_noise_calibration.py checks that it is current."""
from __future__ import annotations

from central_ivhm.noise_model import CALIBRATION_FILE
from ivhm_offline.calibration import calibrate

if __name__ == '__main__':
    calibrate()
    print(f'wrote {CALIBRATION_FILE}')
