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

class NoiseDraws(NamedTuple):
    """One sample's standard normal draws of the sensor noise (scaled by the noise levels in
    :func:`measure`); a pre-drawn noise array has these columns, one row per control sample."""

    angle: float
    force_flexor: float
    force_extensor: float
    pressure_flexor: float
    pressure_extensor: float


NOISE_COLUMNS = len(NoiseDraws._fields)
NO_NOISE = NoiseDraws(0.0, 0.0, 0.0, 0.0, 0.0)


@jit
def noise_draws(noise, row):
    """Row ``row`` of a pre-drawn noise array, or no noise if the array is empty."""
    if noise.shape[0] == 0:
        return NO_NOISE
    return NoiseDraws(noise[row, 0], noise[row, 1], noise[row, 2], noise[row, 3], noise[row, 4])


@jit
def quantise(value, resolution):
    """Encoder quantisation: the nearest multiple of ``resolution`` (0: ideal)."""
    if resolution <= 0.0:
        return value
    return resolution * math.floor(value / resolution + 0.5)


@jit
def measure(theta, omega, force_flexor, force_extensor, gauge_flexor, gauge_extensor, resolution, velocity_mode,
            previous_angle, period, draws, angle_noise, force_noise, pressure_noise):
    """The :class:`Frame` the rig's sensors report for the true state; ``draws``: this sample's
    :class:`NoiseDraws`.

    velocity_mode 0: the true rate sampled (model_spec §16.9); 1: backward difference of the
    encoder angle over one period (``previous_angle``; NaN on the first sample gives 0).
    """
    angle = quantise(theta + angle_noise * draws.angle, resolution)
    if velocity_mode == 0:
        velocity = omega
    elif math.isnan(previous_angle):
        velocity = 0.0
    else:
        velocity = (angle - previous_angle) / period
    return Frame(angle, velocity, force_flexor + force_noise * draws.force_flexor,
                 force_extensor + force_noise * draws.force_extensor, gauge_flexor + pressure_noise * draws.pressure_flexor,
                 gauge_extensor + pressure_noise * draws.pressure_extensor)
