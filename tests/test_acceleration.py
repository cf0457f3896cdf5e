"""The inertial acceleration: its estimate on the simulator's known acceleration and on
a rotation-only motion, the body-frame outputs in C and Python, and its scoring against
optical positions (``epahrs bench --acceleration``): the truth from positions of known
acceleration, the attitude-derived acceleration as an identity."""

import math

import numpy as np
import pytest

from epahrs import Estimator
from epahrs.config import preset
from epahrs.evaluation import acceleration, metrics
from epahrs.evaluation.bench import acceleration_bench
from epahrs.data.readers import resample
from epahrs.data.log import Log
from epahrs.data.simulator import Noise, dcms, simulate
from epahrs.models.default import model, params_of
from epahrs.symbolic import quaternion as quat
from epahrs.engines.runs import make_estimator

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


def test_the_score_is_the_rms_of_a_known_error():
    """``score_log`` on positions of known acceleration (0.5 and 0.25 Hz oscillations,
    scored over 32 s, whole periods of both): the exact acceleration scores 1.7e-4 m/s²
    (measured: the low-pass and the differences), the exact one plus a constant ``c``
    scores ``|c|`` (measured 8.9e-9 relative), the exact one ``k`` samples late the
    analytic ``√(Σ 2 A² sin²(ω k Δt / 2))`` (4.0e-5 relative), zero the truth's RMS."""
    t = np.arange(int(40 * RATE)) / RATE
    w1, w2 = 2 * math.pi * 0.5, 2 * math.pi * 0.25
    a1, a2 = 0.3 * w1**2, 0.5 * w2**2
    pos = np.column_stack([0.3 * np.sin(w1 * t), 0.5 * np.cos(w2 * t), 0.1 * t])

    def exact(at):
        return np.column_stack([-a1 * np.sin(w1 * at), -a2 * np.cos(w2 * at), 0 * at])

    move = (t >= 4) & (t < 36)
    log = Log("oscillation", t, np.zeros((len(t), 3)), np.zeros((len(t), 3)), np.ones((len(t), 3)), None, move, pos=pos)
    c, k = np.array([0.3, -0.4, 1.2]), 10
    tau = k / RATE
    scored = acceleration.score_log(log, {"exact": exact(t), "offset": exact(t) + c, "late": exact(t - tau),
                                          "zero": 0 * t[:, None] + np.zeros(3)})
    late = math.sqrt(2 * a1**2 * math.sin(w1 * tau / 2) ** 2 + 2 * a2**2 * math.sin(w2 * tau / 2) ** 2)
    assert scored["exact"] <= 3e-4, scored
    assert abs(scored["offset"] - np.linalg.norm(c)) <= 1e-7 * np.linalg.norm(c), scored
    assert abs(scored["late"] - late) <= 1e-4 * late, (scored, late)
    assert abs(scored["zero"] - math.sqrt((a1**2 + a2**2) / 2)) <= 1e-3 and scored["zero"] == scored["truth_rms"]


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


def _accelerating(t):
    return np.array([1.5 * math.sin(math.pi * t), 0.8 * math.cos(0.6 * math.pi * t), 0.5 * math.sin(1.4 * math.pi * t)])


def _turning(t):
    return np.array([0.4 * math.sin(0.7 * t), 0.3 * math.cos(0.5 * t), 0.5])


#: The simulator's samples are instants: its accelerometer and magnetometer describe
#: the sample's time (``reading_lag`` 0).
INSTANTS = {"reading_lag": 0.0}


def _run_c(rec, name="default", **changes):
    est = make_estimator(model, "c", "double", params_of(preset(name, frame=rec.frame, **{**INSTANTS, **changes})))
    est.init(acc=rec.acc[0], mag=rec.mag[0])
    return est.run(rec.gyr[1:], rec.acc[1:], rec.mag[1:], rec.dt if hasattr(rec, "dt") else np.diff(rec.t))


def test_the_estimated_acceleration_is_what_its_attitude_allows():
    """The simulator's known acceleration (1.25 m/s² RMS, turning, sensor noise without
    bias; its samples instants), after 5 s: the default preset's ``a`` errs by 0.2734 m/s² RMS (measured), as
    ``C(q̃)ᵀ f + g`` with its own attitude does (0.2733: the two differ by the last
    correction, ``a`` being taken at the predicted attitude). The bounds: 0.1 % of that
    ratio, and the measured error + 10 %; ``a`` held at zero (the former default) errs by
    the signal itself, 1.25."""
    rec = simulate(_turning, _accelerating, 30.0, RATE, noise=Noise(bias0=(0, 0, 0), bias_drive=0), frame="ENU")
    run = _run_c(rec)
    late = slice(int(5 * RATE), None)

    def rms(est):
        return float(np.sqrt(np.sum((est - rec.a[1:])[late] ** 2, axis=1).mean()))

    ours, own = rms(run["acceleration"]), rms(acceleration.from_attitude(run["q"], rec.acc[1:]))
    assert ours <= 1.001 * own and ours <= 0.30, (ours, own)


def test_a_rotation_only_motion_gives_a_zero_estimate():
    """Turning without translation, noise-free: the estimated acceleration is zero to
    rounding (measured 1.9e-14 m/s²)."""
    rec = simulate(_turning, lambda t: np.zeros(3), 20.0, RATE,
                   noise=Noise(gyr=0, acc=0, mag=0, bias0=(0, 0, 0), bias_drive=0), frame="ENU")
    assert np.abs(_run_c(rec)["acceleration"]).max() <= 1e-12


def test_readings_of_the_interval_are_turned_to_the_sample():
    """Turning (up to 1.7 rad/s) without translation, noise-free, the readings means over
    their interval (the simulator at 2 kHz averaged by blocks of 10 to 200 Hz, as
    ``--resample`` averages; the truth at each block's last sample): after 5 s, with
    ``reading_lag`` 0.5 (the default) the acceleration is 0.0013 m/s² RMS and the
    attitude errs by 0.080° RMS (measured), against 0.0119 and 0.223° with
    ``reading_lag`` 0, and 0.0274 for ``C(q)ᵀ f + g`` with the true attitude. Bounds: the
    measured values + 50 %, and a quarter of the others."""
    fast = 10
    rec = simulate(lambda t: 3 * _turning(t), lambda t: np.zeros(3), 30.0, RATE * fast,
                   noise=Noise(gyr=0, acc=0, mag=0, bias0=(0, 0, 0), bias_drive=0), frame="ENU")
    log = resample(Log("mean", rec.t, rec.gyr, rec.acc, rec.mag, rec.q, frame="ENU"), fast)
    late = slice(int(5 * RATE), None)

    def rms(v):
        return float(np.sqrt(np.mean(np.sum(np.reshape(v, (len(v), -1))[late] ** 2, axis=1))))

    runs = {lag: _run_c(log, reading_lag=lag) for lag in (0.5, 0.0)}
    acc = {lag: rms(r["acceleration"]) for lag, r in runs.items()}
    att = {lag: rms(metrics.error_angles(r["q"], log.q_ref[1:])[0]) for lag, r in runs.items()}
    true_attitude = rms(acceleration.from_attitude(log.q_ref[1:], log.acc[1:]))
    assert acc[0.5] <= 0.002 and 4 * acc[0.5] <= min(acc[0.0], true_attitude), (acc, true_attitude)
    assert att[0.5] <= 0.12 and 2.5 * att[0.5] <= att[0.0], att


def test_linear_acceleration_and_gravity_in_c_and_python():
    """The outputs ``linear`` (``C(q) a``) and ``gravity`` (``−C(q) g``): the C getters
    equal the Python outputs, each the rotation of the estimate it is defined from (to
    rounding: measured 2e-16), and after the start-up their sum is the accelerometer to
    within the last tilt correction (measured 1.8e-3 m/s²)."""
    rec = simulate(_turning, _accelerating, 4.0, RATE, noise=Noise(bias0=(0, 0, 0), bias_drive=0), frame="ENU")
    c = _run_c(rec)
    py = Estimator(preset("default", frame="ENU", **INSTANTS)).init(acc=rec.acc[0], mag=rec.mag[0])
    run = py.run(rec.gyr[1:], rec.acc[1:], rec.mag[1:], rec.dt)
    for name in ("linear", "gravity"):
        assert np.abs(c[name] - run[name]).max() <= 1e-12
    g = np.array([0.0, 0.0, -acceleration.G0])
    to_body = dcms(run["q"])
    assert np.abs(run["linear"] - np.einsum("nij,nj->ni", to_body, run["acceleration"])).max() <= 1e-12
    assert np.abs(run["gravity"] + to_body @ g).max() <= 1e-12
    after = slice(int(2.5 * RATE), None)
    assert np.abs(run["linear"] + run["gravity"] - rec.acc[1:])[after].max() <= 5e-3
    assert np.allclose(py.linear_acceleration, run["linear"][-1]) and np.allclose(py.gravity, run["gravity"][-1])
