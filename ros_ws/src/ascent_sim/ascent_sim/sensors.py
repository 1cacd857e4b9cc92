"""The sensor model: what the vehicle's sensors add to each bus channel, per 10 Hz sample
(two IMU grades from data-sheet figures, biases drawn once per flight and white noise once
per sample, from one seeded generator in a fixed order). Figures, formulas and the
per-channel sigmas: docs/sensor_noise.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ascent_model.anomalies import MILLI_G_FT_S2
from ascent_model.vehicle import EARTH_RADIUS, G0
from ivhm_common import bus

DEG = math.pi / 180.0
#: Speed (ft/s) below which the flight path angle and its rate are computed as at this
#: speed: on the pad the velocity direction is undefined.
SPEED_FLOOR_FT_S = 10.0


@dataclass(frozen=True)
class Grade:
    """The data-sheet figures of one IMU grade (1 sigma)."""

    name: str
    gyro_arw_deg_rt_h: float        # angle random walk, deg/sqrt(h)
    gyro_bias_deg_h: float          # gyro bias, deg/h
    accel_vrw_ft_s_rt_h: float      # velocity random walk, ft/s/sqrt(h)
    accel_bias_micro_g: float       # accelerometer bias, micro-g


GRADES: dict[str, Grade] = {g.name: g for g in (
    # Ring-laser-gyro navigation IMU (HG9900 class); its sheet gives no VRW: one tenth
    # of the tactical figure is assumed.
    Grade('navigation', gyro_arw_deg_rt_h=0.002, gyro_bias_deg_h=0.003,
          accel_vrw_ft_s_rt_h=0.0065, accel_bias_micro_g=25.0),
    # Tactical IMU (HG1700 class).
    Grade('tactical', gyro_arw_deg_rt_h=0.125, gyro_bias_deg_h=1.0,
          accel_vrw_ft_s_rt_h=0.065, accel_bias_micro_g=1000.0),
)}
DEFAULT_GRADE = 'navigation'

#: Grade-independent sensors (1 sigma, white): the GPS-aided navigation solution's
#: position (ft) and velocity (ft/s) per axis, and the gimbal's angle pick-offs (rad,
#: 2 arcsec resolvers on the engine bell and on the actuator).
POSITION_FT = 3.0
VELOCITY_FT_S = 0.03
PICKOFF_RAD = 2.0 / 3600.0 * DEG


@dataclass(frozen=True)
class SampleSigmas:
    """One grade's 1-sigma figures converted to one bus sample of ``dt`` seconds."""

    gyro_white_rad_s: float     # ARW / sqrt(dt)
    gyro_bias_rad_s: float
    accel_white_ft_s2: float    # VRW / sqrt(dt)
    accel_bias_ft_s2: float     # bias * g0
    pitch_white_rad: float      # ARW * sqrt(dt): the angle walk within one sample
    pitch_bias_rad: float       # alignment tilt: accelerometer bias / g0


def sample_sigmas(grade: Grade, scale: float = 1.0,
                  dt_s: float = bus.SAMPLE_INTERVAL_S) -> SampleSigmas:
    """The grade's figures at one sample, multiplied by ``scale``."""
    arw = grade.gyro_arw_deg_rt_h * DEG / 60.0          # rad/sqrt(s)
    vrw = grade.accel_vrw_ft_s_rt_h / 60.0              # ft/s/sqrt(s)
    accel_bias = grade.accel_bias_micro_g * 1e-6 * G0   # ft/s^2
    return SampleSigmas(
        gyro_white_rad_s=scale * arw / math.sqrt(dt_s),
        gyro_bias_rad_s=scale * grade.gyro_bias_deg_h * DEG / 3600.0,
        accel_white_ft_s2=scale * vrw / math.sqrt(dt_s),
        accel_bias_ft_s2=scale * accel_bias,
        pitch_white_rad=scale * arw * math.sqrt(dt_s),
        pitch_bias_rad=scale * accel_bias / G0)


#: The per-flight bias sources, in the order of their draws.
BIAS_SOURCES = ('accel_tangential', 'accel_normal', 'body_gyro', 'engine_gyro', 'pitch')
# Per sample, the white sources, in the order of their draws (as SensorSuite.measure
# unpacks them).
_WHITE = ('downrange', 'altitude', 'velocity', 'flight_path', 'gimbal_angle', 'engine_gyro',
          'body_gyro', 'pitch', 'accel_tangential', 'accel_normal', 'actuator_position')


class SensorSuite:
    """Corrupts consecutive bus samples (state, accel, servo in bus channel order) with one
    flight's seeded sensor errors. For calibration, ``white=False`` switches the white
    noise off and ``bias_draws`` sets the biases (in sigmas, BIAS_SOURCES order) instead
    of drawing them; the white draws stay the same either way."""

    def __init__(self, grade: str, scale: float, seed: int,
                 dt_s: float = bus.SAMPLE_INTERVAL_S, white: bool = True,
                 bias_draws: tuple[float, ...] | None = None):
        if grade not in GRADES:
            raise ValueError(f'grade must be one of {tuple(GRADES)}, not {grade!r}')
        if not (math.isfinite(scale) and scale >= 0.0):
            raise ValueError(f'scale must be finite and >= 0, not {scale}')
        self.sigmas = sample_sigmas(GRADES[grade], scale, dt_s)
        self.scale = scale
        self._dt_s = dt_s
        self._white = 1.0 if white else 0.0
        self._rng = np.random.default_rng(seed)
        s = self.sigmas
        draws = self._rng.standard_normal(len(BIAS_SOURCES))
        if bias_draws is not None:
            draws = np.asarray(bias_draws, dtype=float).reshape(len(BIAS_SOURCES))
        # Python floats, here and below: the same values, cheaper arithmetic than numpy's
        # scalars in the per-sample sums.
        self._bias = dict(zip(BIAS_SOURCES, (draws * np.array(
            [s.accel_bias_ft_s2, s.accel_bias_ft_s2, s.gyro_bias_rad_s, s.gyro_bias_rad_s,
             s.pitch_bias_rad])).tolist()))
        # The body gyro's noise one sample before the first: body_accel differences it.
        self._last_body_gyro = self._white * s.gyro_white_rad_s * self._rng.standard_normal()

    def measure(self, state, accel, servo) -> tuple[list[float], list[float], list[float]]:
        """The sensed values of the next sample (true values in, bus order)."""
        s, b = self.sigmas, self._bias
        (downrange, altitude, velocity, flight_path, gimbal_angle, engine_gyro, body_gyro_draw,
         pitch, accel_tangential, accel_normal, actuator_position) = (
            self._white * self._rng.standard_normal(len(_WHITE))).tolist()
        kappa, h, v, gamma, delta, omega_e, omega, theta = state
        velocity_rate, gamma_rate, body_accel = accel
        x_act, x_d = servo
        speed = max(abs(v), SPEED_FLOOR_FT_S)
        velocity_sigma = self.scale * VELOCITY_FT_S
        body_gyro = s.gyro_white_rad_s * body_gyro_draw
        sensed_state = [
            kappa + self.scale * POSITION_FT / EARTH_RADIUS * downrange,
            h + self.scale * POSITION_FT * altitude,
            v + velocity_sigma * velocity,
            gamma + velocity_sigma / speed * flight_path,
            delta + self.scale * PICKOFF_RAD * gimbal_angle,
            omega_e + s.gyro_white_rad_s * engine_gyro + b['engine_gyro'],
            omega + body_gyro + b['body_gyro'],
            theta + s.pitch_white_rad * pitch + b['pitch'],
        ]
        sensed_accel = [
            velocity_rate + s.accel_white_ft_s2 * accel_tangential + b['accel_tangential'],
            gamma_rate + (s.accel_white_ft_s2 * accel_normal + b['accel_normal']) / speed,
            body_accel + (body_gyro - self._last_body_gyro) / self._dt_s,
        ]
        self._last_body_gyro = body_gyro
        sensed_servo = [x_act + self.scale * PICKOFF_RAD * actuator_position, x_d]
        return sensed_state, sensed_accel, sensed_servo


def with_accelerometer_bias(accel: list[float], bias_milli_g: float) -> list[float]:
    """The sensed accel channels (bus order) with the accelerometer_bias anomaly added to
    velocity_rate: a tangential accelerometer fault the noise model's per-flight constant
    bias does not describe (it has an onset); on a noise-free bus too."""
    return [accel[0] + bias_milli_g * MILLI_G_FT_S2, *accel[1:]]


def corrupt(state: np.ndarray, accel: np.ndarray, servo: np.ndarray, suite: SensorSuite
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A whole flight's true bus arrays (n x 8, n x 3, n x 2) as the sensors report them:
    the same values as the simulator's, sample by sample, from the same suite."""
    rows = [suite.measure(x, a, u) for x, a, u in zip(state, accel, servo)]
    return tuple(np.array([row[i] for row in rows]) for i in range(3))
