"""The checks every entry point makes of its input (Python estimator, C loader, CLI),
and the rule the generated C's ``dt`` test follows: a bad value gives a
``ValueError`` naming it (and the sample), before anything changes."""

from __future__ import annotations

import math

import numpy as np

#: rad, the most the gyro may turn over one sample (the kinematic step's series is
#: exact to ~1e-13 up to this): a longer ``dt`` is refused.
MAX_TURN = 2 * math.pi


def check_vector(value, field, index=None, size=3, nonzero=False):
    """``value`` as a finite float vector of ``size``, or ``ValueError`` naming it."""
    where = f"sample {index}: " if index is not None else ""
    arr = np.asarray(value, dtype=float).ravel()
    if arr.shape != (size,):
        raise ValueError(f"{where}{field} must have {size} components, got shape {np.shape(value)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{where}{field} is not finite: {arr.tolist()}")
    if nonzero and not np.any(arr != 0):
        raise ValueError(f"{where}{field} is a zero vector")
    return arr


def check_dt(dt, index=None, gyr=None):
    """``dt`` as a float, or ``ValueError``: not finite, ``<= 0``, or (with ``gyr``) so
    long that the gyro turns more than :data:`MAX_TURN` over it."""
    where = f"sample {index}: " if index is not None else ""
    dt = float(dt)
    if not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"{where}dt must be finite and > 0, got {dt}")
    if gyr is not None and float(np.dot(gyr, gyr)) * dt * dt > MAX_TURN**2:
        raise ValueError(f"{where}dt = {dt:g} s is too long for the gyro: it turns more than 2 pi")
    return dt


def reading(mag):
    """A log's magnetometer row as ``update`` takes it: ``None`` (no reading) for three
    NaN, else the row (a partly NaN row is then refused by name)."""
    mag = np.asarray(mag, dtype=float)
    return None if mag.shape == (3,) and np.all(np.isnan(mag)) else mag


def check_sample(gyr, acc, mag, dt, index):
    """``(gyr, acc, mag, dt)`` of sample ``index`` checked as every ``update`` checks
    them (:func:`check_vector`, the accelerometer and magnetometer nonzero, :func:`check_dt`;
    ``mag`` may be ``None``: no magnetometer reading)."""
    gyr = check_vector(gyr, "gyr", index)
    acc = check_vector(acc, "acc", index, nonzero=True)
    mag = None if mag is None else check_vector(mag, "mag", index, nonzero=True)
    return gyr, acc, mag, check_dt(dt, index, gyr)


def finite_with_unit(state, q):
    """``state`` finite and its quaternion ``q`` (a slice of it) unit to 1e-3, as the
    generated C checks before it accepts a state."""
    q = state[q]
    return bool(np.all(np.isfinite(state))) and 0.999 < float(q @ q) < 1.001
