"""The paper's scenarios (§5; docs/benchmarks.md, "The paper's scenarios"): seeded, deterministic, documented.

- ``paper-sim`` (Fig. 2): a smooth rotation about all three axes, an inertial
  acceleration ``a = [sin(2π f_a t), 0, 0]`` m/s² in N, gyro bias and noise per §2,
  and the estimate started ``init_error_deg`` away from the truth (about the axis
  ``[1, 1, 1]/√3``). Scored from ``t = 30 s`` of 60 s.
- ``paper-exp`` (Fig. 4 protocol): at ``q = [1, 0, 0, 0]`` for 10 s, turned 60°
  away about ``[1, 0.5, 0.3]`` (a cosine profile, 5 s) and back (5 s), then still
  for 20 s; ``[2, sin(2π f_a t), 0]`` m/s² added to the accelerometer channels
  throughout. The estimate starts at the truth. Scored after the return (t ≥ 25 s).

Both run at 100 Hz in NED with a unit field of dip 60°; ``f_a = 0.5 Hz``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..symbolic import quaternion as quat
from .simulator import Noise, Recording, simulate

RATE_HZ = 100.0
F_A_HZ = 0.5
INIT_AXIS = np.ones(3) / math.sqrt(3)


@dataclasses.dataclass
class Scenario:
    name: str
    recording: Recording
    q0_est: np.ndarray  #: where the estimators start
    score_from: float  #: s, start of the RMSE window
    description: str


def sim_rate(t):
    """Smooth body rate of ``paper-sim`` (rad/s)."""
    return np.array([
        0.6 * math.sin(2 * math.pi * 0.05 * t),
        0.4 * math.cos(2 * math.pi * 0.07 * t + 0.5),
        0.5 * math.sin(2 * math.pi * 0.03 * t + 1.0),
    ])


def paper_sim(init_error_deg=90.0, accel=True, duration=60.0, seed=1, noise=Noise()):
    """The ``paper-sim`` scenario; ``accel=False`` removes the inertial acceleration."""
    amp = 1.0 if accel else 0.0
    rec = simulate(
        sim_rate,
        lambda t: np.array([amp * math.sin(2 * math.pi * F_A_HZ * t), 0.0, 0.0]),
        duration, RATE_HZ, noise=noise, seed=seed,
    )
    q0_est = quat.product(rec.q[0], quat.from_rotvec(math.radians(init_error_deg) * INIT_AXIS))
    return Scenario(
        "paper-sim", rec, q0_est, score_from=min(30.0, duration / 2),
        description=f"smooth rotation, a = [{amp:g} sin(2π·{F_A_HZ:g} t), 0, 0] m/s², "
                    f"start {init_error_deg:g}° off",
    )


EXP_AXIS = np.array([1.0, 0.5, 0.3]) / np.linalg.norm([1.0, 0.5, 0.3])
EXP_ANGLE = math.radians(60.0)


def exp_rate(t):
    """Body rate of ``paper-exp``: 60° away over 10-15 s, back over 15-20 s."""
    if 10.0 <= t < 15.0:
        return EXP_AXIS * EXP_ANGLE * math.pi / 10 * math.sin(math.pi * (t - 10.0) / 5)
    if 15.0 <= t < 20.0:
        return -EXP_AXIS * EXP_ANGLE * math.pi / 10 * math.sin(math.pi * (t - 15.0) / 5)
    return np.zeros(3)


def paper_exp(duration=40.0, seed=2, noise=Noise(), offset=2.0, sine=1.0):
    """The ``paper-exp`` scenario: ``[offset, sine·sin(2π f_a t), 0]`` m/s² on the
    accelerometer channels."""
    rec = simulate(
        exp_rate, lambda t: np.zeros(3), duration, RATE_HZ, noise=noise, seed=seed,
        acc_offset_fn=lambda t: np.array([offset, sine * math.sin(2 * math.pi * F_A_HZ * t), 0.0]),
    )
    return Scenario(
        "paper-exp", rec, rec.q[0].copy(), score_from=min(25.0, 0.625 * duration),
        description=f"still, 60° away and back, [{offset:g}, {sine:g} sin(2π·{F_A_HZ:g} t), 0] m/s² "
                    "on the accelerometer",
    )


SCENARIOS = {"paper-sim": paper_sim, "paper-exp": paper_exp}


def scenario(name, **kwargs):
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; choose one of {sorted(SCENARIOS)}")
    return SCENARIOS[name](**kwargs)
