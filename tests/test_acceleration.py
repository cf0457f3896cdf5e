"""Scoring the inertial acceleration against optical positions (``epahrs bench
--acceleration``): the truth from positions of known acceleration, the attitude-derived
acceleration as an identity, and a rotation-only motion."""

import math

import numpy as np
import pytest

from epahrs.evaluation import acceleration
from epahrs.evaluation.bench import acceleration_bench
from epahrs.evaluation.log import Log
from epahrs.evaluation.simulator import Noise, simulate
from epahrs.symbolic import quaternion as quat

RATE = 200.0


def test_the_truth_is_the_positions_second_derivative():
    """Positions of a 0.5 Hz and a 0.2 Hz oscillation: the truth is their analytic
    acceleration away from the ends, to 8.2e-5 of its peak (measured; the 5 Hz low-pass
    passes 0.5 Hz unchanged, the differences err by (ω dt)²/12), and to 1.2e-3 with 5 %
    of the positions missing (interpolated)."""
    t = np.arange(int(40 * RATE)) / RATE
    w1, w2 = 2 * math.pi * 0.5, 2 * math.pi * 0.2
    pos = np.column_stack([0.3 * np.sin(w1 * t), 0.5 * np.cos(w2 * t), 0.1 * t])
    exact = np.column_stack([-0.3 * w1**2 * np.sin(w1 * t), -0.5 * w2**2 * np.cos(w2 * t), 0 * t])
    gaps = pos.copy()
    gaps[np.random.default_rng(0).random(len(t)) < 0.05] = np.nan
    inner = slice(int(2 * RATE), -int(2 * RATE))
    for p, bound in ((pos, 2e-4), (gaps, 2e-3)):
        err = np.abs(acceleration.true_acceleration(t, p) - exact)[inner].max() / np.abs(exact).max()
        assert err <= bound, err


def test_the_acceleration_an_attitude_implies_is_an_identity():
    """``C(q)ᵀ f + g`` with the true attitude and a noise-free specific force ``f =
    C(q)(a − g)`` is ``a`` (to rounding), for random attitudes."""
    rng = np.random.default_rng(1)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    a = rng.normal(size=(50, 3)) * 3
    g = np.array([0.0, 0.0, -acceleration.G0])
    f = np.array([quat.rotate_to_body(qk, ak - g) for qk, ak in zip(q, a)])
    assert np.abs(acceleration.from_attitude(q, f) - a).max() <= 1e-12


def test_a_rotation_only_motion_has_zero_acceleration():
    """The simulator's turning motion without translation (noise-free): the truth from
    constant positions is zero, and the attitude-derived acceleration with the true
    attitude scores zero against it."""
    rec = simulate(lambda t: np.array([0.4 * math.sin(t), 0.3, -0.2 * math.cos(0.5 * t)]), lambda t: np.zeros(3),
                   20.0, RATE, noise=Noise(gyr=0, acc=0, mag=0, bias0=(0, 0, 0), bias_drive=0), frame="ENU")
    log = Log("turning", rec.t, rec.gyr, rec.acc, rec.mag, rec.q, np.ones(len(rec.t), bool), pos=np.zeros((len(rec.t), 3)))
    scored = acceleration.score_log(log, {"truth attitude": acceleration.from_attitude(rec.q, rec.acc)})
    assert scored["truth_rms"] == 0.0 and scored["truth attitude"] <= 1e-6, scored


def test_logs_without_positions_are_refused():
    log = Log("nopos", np.arange(10) / RATE, np.zeros((10, 3)), np.tile([0, 0, 9.81], (10, 1)), np.ones((10, 3)))
    with pytest.raises(ValueError, match="no reference positions"):
        acceleration.score_log(log, {})
    with pytest.raises(ValueError, match="no trial has reference positions"):
        acceleration_bench([log])
