"""Sensor models: encoder, velocity estimate, two load cells, two pressure sensors.

A sensor frame is a flat float array indexed by the constants below; it is all a controller sees.
"""

import math

from pamarm._jit import jit

FRAME_ANGLE, FRAME_VELOCITY, FRAME_FORCE_FLEXOR, FRAME_FORCE_EXTENSOR, FRAME_PRESSURE_FLEXOR, FRAME_PRESSURE_EXTENSOR = range(6)
FRAME_SIZE = 6
FRAME_NAMES = ("angle", "velocity", "force_flexor", "force_extensor", "pressure_flexor", "pressure_extensor")

#: Column order of a pre-drawn noise array (one row per control sample): angle, two forces,
#: two pressures (standard normal; scaled by the sensor noise levels in ``measure``).
NOISE_COLUMNS = 5


@jit
def quantise(value, resolution):
    """Encoder quantisation: the nearest multiple of ``resolution`` (0: ideal)."""
    if resolution <= 0.0:
        return value
    return resolution * math.floor(value / resolution + 0.5)


@jit(inline="always")
def measure(frame, theta, omega, force_flexor, force_extensor, gauge_flexor, gauge_extensor,
            resolution, velocity_mode, previous_angle, period, noise, noise_row, angle_noise, force_noise,
            pressure_noise):
    """Fill ``frame`` with what the rig's sensors report for the true state.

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
    frame[FRAME_ANGLE] = angle
    if velocity_mode == 0:
        frame[FRAME_VELOCITY] = omega
    elif math.isnan(previous_angle):
        frame[FRAME_VELOCITY] = 0.0
    else:
        frame[FRAME_VELOCITY] = (angle - previous_angle) / period
    frame[FRAME_FORCE_FLEXOR] = force_flexor + n_f1
    frame[FRAME_FORCE_EXTENSOR] = force_extensor + n_f2
    frame[FRAME_PRESSURE_FLEXOR] = gauge_flexor + n_p1
    frame[FRAME_PRESSURE_EXTENSOR] = gauge_extensor + n_p2
    return angle
