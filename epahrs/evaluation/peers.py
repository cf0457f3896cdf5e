"""Open filters to compare with (PyPI extra ``bench``), each with its conventions and
units converted so that it returns quaternions body → N (ENU here), like ours.

- VQF (``vqf``): the real-time filter, ``VQF(Ts).updateBatch``, its 9D quaternion
  (body → ENU), default parameters.
- Fusion (``imufusion``): gyro in °/s, accelerometer in g; ENU convention; the
  settings of its README example (gain 0.5, rejection 10°, 5 s timeout).
- Madgwick and Mahony (``ahrs`` 0.4): default gains, MARG update, rad/s and m/s².
  Its Mahony returns body → ENU; its Madgwick body → NWU (x north, y west), turned
  to ENU by +90° about z.

The conversions were found by trying the candidate frame maps (identity, NED → ENU,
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


def run_vqf(log):
    from vqf import VQF

    dt = 1.0 / log.rate
    filt = VQF(dt)
    out = filt.updateBatch(np.ascontiguousarray(log.gyr), np.ascontiguousarray(log.acc),
                           np.ascontiguousarray(log.mag))
    return np.asarray(out["quat9D"])


def run_fusion(log):
    import imufusion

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
        ahrs.update(gyr_dps[k], acc_g[k], log.mag[k])
        out[k] = ahrs.get_quaternion()
    return out


def run_madgwick(log):
    from ahrs.filters import Madgwick

    filt = Madgwick(gyr=log.gyr, acc=log.acc, mag=log.mag, frequency=log.rate)
    return _left(np.asarray(filt.Q), ENU_FROM_NWU)


def run_mahony(log):
    from ahrs.filters import Mahony

    return np.asarray(Mahony(gyr=log.gyr, acc=log.acc, mag=log.mag, frequency=log.rate).Q)


RUNNERS = {"vqf": run_vqf, "fusion": run_fusion, "madgwick": run_madgwick, "mahony": run_mahony}


def run_peer(name, log):
    if name not in RUNNERS:
        raise ValueError(f"unknown peer {name!r}; choose from {', '.join(PEERS)}")
    try:
        return RUNNERS[name](log)
    except ImportError as exc:
        raise ValueError(f"peer {name} needs the optional extra: pip install 'epahrs[bench]' ({exc})") from None
