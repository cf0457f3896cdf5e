"""Open filters to compare with (PyPI extra ``bench``), each with its conventions and
units converted so that it returns quaternions body → N (ENU here), like ours.

- VQF (``vqf``): the real-time filter, ``VQF(Ts).updateBatch``, its 9D quaternion
  (body → ENU), default parameters; its 6D one for a log without a magnetometer.
- Fusion (``imufusion``): gyro in °/s, accelerometer in g; ENU convention; the
  settings of its README example (gain 0.5, rejection 10°, 5 s timeout).
- Madgwick and Mahony (``ahrs`` 0.4): default gains, MARG update (IMU update without
  a magnetometer), rad/s and m/s².
  Its Mahony returns body → ENU; its Madgwick body → NWU (x north, y west), turned
  to ENU by +90° about z.

A sample without a magnetometer (a row of NaN) goes to each filter's own way of
running without one. The conversions were found by trying the candidate frame maps (identity, NED → ENU,
±90° about z, and their conjugates) on trial 02 (the right one gives 1.4-1.7°, every
other one 58-180°), and are pinned by a test.
"""

from __future__ import annotations

import math

import numpy as np

from ..symbolic import quaternion as quat

G_STD = 9.80665
#: NWU → ENU: +90° about the common up axis.
ENU_FROM_NWU = quat.from_rotvec([0.0, 0.0, math.pi / 2])
PEERS = ("vqf", "fusion", "madgwick", "mahony")


def _left(qs, p):
    """``p ⊗ q`` for every row ``q`` (a change of the earth frame)."""
    w1, v1 = p[0], p[1:]
    w2, v2 = qs[:, :1], qs[:, 1:]
    w = w1 * w2 - (v2 @ v1)[:, None]
    v = w1 * v2 + w2 * v1 + np.cross(v1, v2)
    return np.hstack([w, v])


def _mag_rows(log):
    """``(present, none)``: the samples with a magnetometer reading (``Log.mag_present``),
    and whether no sample has one."""
    present = log.mag_present
    return present, not present.any()


def run_vqf(log):
    """Its 9D quaternion; without any magnetometer its 6D one; a sample without one is
    given a zero vector, VQF's documented way to skip a magnetometer sample."""
    from vqf import VQF

    present, none = _mag_rows(log)
    filt = VQF(1.0 / log.rate)
    gyr, acc = np.ascontiguousarray(log.gyr), np.ascontiguousarray(log.acc)
    if none:
        return np.asarray(filt.updateBatch(gyr, acc)["quat6D"])
    mag = np.where(present[:, None], log.mag, 0.0)
    return np.asarray(filt.updateBatch(gyr, acc, np.ascontiguousarray(mag))["quat9D"])


def run_vqf_offline(log):
    """``offlineVQF``, VQF's acausal variant (the whole log at once): its 9D quaternion,
    without any magnetometer its 6D one."""
    from vqf import offlineVQF

    present, none = _mag_rows(log)
    gyr, acc = np.ascontiguousarray(log.gyr), np.ascontiguousarray(log.acc)
    mag = np.ascontiguousarray(np.where(present[:, None], log.mag, 0.0))
    out = offlineVQF(gyr, acc, None if none else mag, 1.0 / log.rate)
    return np.asarray(out["quat6D"] if none else out["quat9D"])


def run_fusion(log):
    """Its update, or ``update_no_magnetometer`` at a sample without a magnetometer."""
    import imufusion

    present, _ = _mag_rows(log)
    rate = log.rate
    ahrs = imufusion.Ahrs()
    s = imufusion.AhrsSettings()
    s.convention, s.gain, s.gyroscope_range = imufusion.CONVENTION_ENU, 0.5, 2000.0
    s.acceleration_rejection, s.magnetic_rejection = 10.0, 10.0
    s.rejection_timeout, s.sample_rate = 5.0 * rate, rate
    ahrs.set_settings(s)
    gyr_dps, acc_g = np.degrees(log.gyr), log.acc / G_STD
    out = np.empty((len(log), 4))
    for k in range(len(log)):
        if present[k]:
            ahrs.update(gyr_dps[k], acc_g[k], log.mag[k])
        else:
            ahrs.update_no_magnetometer(gyr_dps[k], acc_g[k])
        out[k] = ahrs.get_quaternion()
    return out


def _ahrs_filter(cls, log):
    """An ``ahrs`` filter over the log: its batch MARG update, its IMU update without a
    magnetometer, and sample by sample (MARG or IMU) when only some samples have one."""
    present, none = _mag_rows(log)
    if present.all() or none:
        return np.asarray(cls(gyr=log.gyr, acc=log.acc, mag=None if none else log.mag, frequency=log.rate).Q)
    filt = cls(frequency=log.rate)
    q = np.empty((len(log), 4))
    q[0] = cls(gyr=log.gyr[:1], acc=log.acc[:1], mag=log.mag[:1] if present[0] else None, frequency=log.rate).Q[0]
    for k in range(1, len(log)):
        q[k] = (filt.updateMARG(q[k - 1], log.gyr[k], log.acc[k], log.mag[k]) if present[k]
                else filt.updateIMU(q[k - 1], log.gyr[k], log.acc[k]))
    return q


def run_madgwick(log):
    from ahrs.filters import Madgwick

    return _left(_ahrs_filter(Madgwick, log), ENU_FROM_NWU)


def run_mahony(log):
    from ahrs.filters import Mahony

    return _ahrs_filter(Mahony, log)


RUNNERS = {"vqf": run_vqf, "fusion": run_fusion, "madgwick": run_madgwick, "mahony": run_mahony,
           "vqf-offline": run_vqf_offline}


def run_peer(name, log):
    if name not in RUNNERS:
        raise ValueError(f"unknown peer {name!r}; choose from {', '.join(PEERS)}")
    try:
        return RUNNERS[name](log)
    except ImportError as exc:
        raise ValueError(f"peer {name} needs the optional extra: pip install 'epahrs[bench]' ({exc})") from None
