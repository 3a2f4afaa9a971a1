"""Sensor models: encoder, velocity estimate, two load cells, two pressure sensors.

A sensor frame (:class:`Frame`, passed by value to the compiled code) is all a controller sees.
"""

import math
from typing import NamedTuple

from pamarm._jit import jit


class Frame(NamedTuple):
    """What the rig's sensors read at one sample (SI; pressures gauge)."""

    angle: float
    velocity: float
    force_flexor: float
    force_extensor: float
    pressure_flexor: float
    pressure_extensor: float


FRAME_NAMES = Frame._fields

#: Column order of a pre-drawn noise array (one row per control sample): angle, two forces,
#: two pressures (standard normal; scaled by the sensor noise levels in ``measure``).
NOISE_COLUMNS = 5


@jit
def quantise(value, resolution):
    """Encoder quantisation: the nearest multiple of ``resolution`` (0: ideal)."""
    if resolution <= 0.0:
        return value
    return resolution * math.floor(value / resolution + 0.5)


@jit
def measure(theta, omega, force_flexor, force_extensor, gauge_flexor, gauge_extensor, resolution, velocity_mode,
            previous_angle, period, noise, noise_row, angle_noise, force_noise, pressure_noise):
    """The :class:`Frame` the rig's sensors report for the true state.

    velocity_mode 0: the true rate sampled (model_spec §16.9); 1: backward difference of the
    encoder angle over one period (``previous_angle``; NaN on the first sample gives 0).
    """
    n_angle = n_f1 = n_f2 = n_p1 = n_p2 = 0.0
    if noise.shape[0] > 0:
        n_angle = angle_noise * noise[noise_row, 0]
        n_f1 = force_noise * noise[noise_row, 1]
        n_f2 = force_noise * noise[noise_row, 2]
        n_p1 = pressure_noise * noise[noise_row, 3]
        n_p2 = pressure_noise * noise[noise_row, 4]
    angle = quantise(theta + n_angle, resolution)
    if velocity_mode == 0:
        velocity = omega
    elif math.isnan(previous_angle):
        velocity = 0.0
    else:
        velocity = (angle - previous_angle) / period
    return Frame(angle, velocity, force_flexor + n_f1, force_extensor + n_f2, gauge_flexor + n_p1, gauge_extensor + n_p2)
