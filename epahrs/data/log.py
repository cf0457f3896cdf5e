"""One recorded IMU log, as every reader returns it, and the checks every reader makes."""

from __future__ import annotations

import dataclasses

import numpy as np

GYRO_MAX_RAD_S = 35.0  #: 2000 °/s: larger readings are a gyro in °/s
ACC_REST_RANGE = (5.0, 15.0)  #: m/s², plausible median |acc|; near 1 is an accelerometer in g


@dataclasses.dataclass
class Log:
    """One recording, one row per sample."""

    name: str
    t: np.ndarray
    gyr: np.ndarray
    acc: np.ndarray
    mag: np.ndarray
    q_ref: np.ndarray | None = None  #: (N, 4) reference, body → N (NaN where missing)
    movement: np.ndarray | None = None  #: (N,) bool, samples to score
    frame: str = "ENU"
    pos: np.ndarray | None = None  #: (N, 3) reference position in N, m (NaN where missing)

    @property
    def rate(self):
        return 1.0 / float(np.median(np.diff(self.t)))

    def __len__(self):
        return len(self.t)

    @property
    def mag_present(self):
        """(N,) bool: the samples with a magnetometer reading (a row of three NaN has none)."""
        return ~np.all(np.isnan(self.mag), axis=1)


def check_log(log):
    """Raise ``ValueError`` for a log no estimator should be given."""
    n = len(log.t)
    where = f"{log.name}: "
    if n < 2:
        raise ValueError(f"{where}needs at least 2 samples, has {n}")
    for name in ("gyr", "acc", "mag"):
        arr = getattr(log, name)
        if arr.shape != (n, 3):
            raise ValueError(f"{where}{name} has shape {arr.shape}, expected ({n}, 3)")
        if np.all(np.isnan(arr)):
            if name == "mag":  # no magnetometer: the estimators run without one
                continue
            raise ValueError(f"{where}the {name} channel is all NaN")
        bad = np.all(np.isnan(arr), axis=0)
        if np.any(bad):
            raise ValueError(f"{where}{name} axis {'xyz'[int(np.argmax(bad))]} is all NaN")
    for name, width in (("q_ref", 4), ("pos", 3)):
        arr = getattr(log, name)
        if arr is not None and arr.shape != (n, width):
            raise ValueError(f"{where}the reference {name} has shape {arr.shape}, expected ({n}, {width})")
    if log.movement is not None and np.shape(log.movement) != (n,):
        raise ValueError(f"{where}the movement mask has shape {np.shape(log.movement)}, expected ({n},)")
    if not np.all(np.isfinite(log.t)):
        raise ValueError(f"{where}time has non-finite values (first at row {int(np.argmax(~np.isfinite(log.t)))})")
    dt = np.diff(log.t)
    if np.any(dt == 0):
        raise ValueError(f"{where}duplicated time at row {int(np.argmax(dt == 0)) + 1}")
    if np.any(dt < 0):
        raise ValueError(f"{where}time is not increasing (goes back at row {int(np.argmax(dt < 0)) + 1})")
    gmax = float(np.nanmax(np.abs(log.gyr)))
    if gmax > GYRO_MAX_RAD_S:
        raise ValueError(f"{where}gyro reaches {gmax:.1f}, more than {GYRO_MAX_RAD_S:g} rad/s (2000 °/s): "
                         "it looks like °/s; convert to rad/s")
    acc_norm = float(np.nanmedian(np.linalg.norm(log.acc, axis=1)))
    if not ACC_REST_RANGE[0] <= acc_norm <= ACC_REST_RANGE[1]:
        hint = "it looks like g; multiply by 9.81" if 0.5 <= acc_norm <= 1.5 else "expected about 9.81 m/s²"
        raise ValueError(f"{where}median |acc| is {acc_norm:.3g}: {hint}")
    return log
