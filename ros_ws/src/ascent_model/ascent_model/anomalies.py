"""Faults outside the estimator's model ("anomalies"), seeded by the simulator alone: their
names, units and the conversion to the units the physics takes. How each enters the
equations: docs/vehicle_model.md. The health monitors and the central node are not told."""
from __future__ import annotations

import math

from .vehicle import G0

#: The thrust line tilted from the engine axis in the pitch plane (deg, in the sense of the
#: gimbal angle delta).
THRUST_MISALIGNMENT = 'thrust_misalignment'
#: A bias added to the sensed velocity_rate from its onset (milli-g), on top of the
#: grade's own constant bias.
ACCELEROMETER_BIAS = 'accelerometer_bias'
#: The aerodynamic centre of pressure moved forward (ft; negative: aft).
CENTER_OF_PRESSURE_SHIFT = 'center_of_pressure_shift'
ANOMALIES: tuple[str, ...] = (THRUST_MISALIGNMENT, ACCELEROMETER_BIAS, CENTER_OF_PRESSURE_SHIFT)
UNITS: dict[str, str] = {THRUST_MISALIGNMENT: 'deg', ACCELEROMETER_BIAS: 'milli-g',
                         CENTER_OF_PRESSURE_SHIFT: 'ft'}
#: Largest |value| a scenario may seed: beyond, the vehicle's own flight control (which
#: does not know the anomaly) cannot hold the attitude with its gimbal, or the "bias" is no
#: longer a sensor fault but a broken accelerometer.
LIMITS: dict[str, float] = {THRUST_MISALIGNMENT: 2.0, ACCELEROMETER_BIAS: 1000.0,
                            CENTER_OF_PRESSURE_SHIFT: 50.0}
#: 1 milli-g in ft/s^2.
MILLI_G_FT_S2 = 1e-3 * G0
DEG = math.pi / 180.0
