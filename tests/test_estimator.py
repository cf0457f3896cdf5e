"""The Python Estimator: input checks, frames, initialisation, presets."""

import math

import numpy as np
import pytest

from epahrs import Config, Estimator, preset
from epahrs.parameters import PARAMETERS
from epahrs.evaluation import metrics
from epahrs.data import scenarios
from epahrs.evaluation.methods import run_epahrs
from epahrs.data.simulator import Noise, simulate
from epahrs.symbolic import quaternion as quat

GOOD = dict(gyr=[0.01, -0.02, 0.03], acc=[0.1, 0.2, -9.8], mag=[0.5, 0.0, 0.86], dt=0.01)


@pytest.fixture(params=["ipopt", "embedded"])
def started(request):
    est = Estimator("default", solver=request.param)
    est.init(acc=GOOD["acc"], mag=GOOD["mag"])
    for _ in range(3):
        est.update(**GOOD)
    return est


@pytest.mark.parametrize(
    "field,value,message",
    [
        ("gyr", [np.nan, 0, 0], "gyr is not finite"),
        ("acc", [0, np.inf, 0], "acc is not finite"),
        ("mag", [0, 0, np.nan], "mag is not finite"),
        ("acc", [0, 0, 0], "acc is a zero vector"),
        ("mag", [0, 0, 0], "mag is a zero vector"),
        ("gyr", [0, 0], "gyr must have 3 components"),
        ("dt", 0.0, "dt must be finite and > 0"),
        ("dt", -0.01, "dt must be finite and > 0"),
        ("dt", np.nan, "dt must be finite and > 0"),
    ],
)
def test_bad_sample_raises_and_leaves_state_unchanged(started, field, value, message):
    before = (np.concatenate([started.x, started.s]), started.samples, started.prediction.copy())
    with pytest.raises(ValueError, match=f"sample 3: {message}"):
        started.update(**{**GOOD, field: value})
    assert np.array_equal(np.concatenate([started.x, started.s]), before[0])
    assert started.samples == before[1]
    assert np.array_equal(started.prediction, before[2])
    started.update(**GOOD)  # and it goes on normally
    assert started.samples == 4


@pytest.mark.parametrize(
    "changes,field",
    [({"tau_acc": 0.0}, "tau_acc"), ({"tau_mag": -1.0}, "tau_mag"), ({"w_mag": -1.0}, "w_mag"), ({"p_a": 0.0}, "p_a"),
     ({"spline_n": 2}, "spline_n"), ({"prediction": "kalman"}, "prediction"), ({"frame": "NWU"}, "frame"),
     ({"start_tau_acc": 0.0}, "start_tau_acc"), ({"bias_tau": 0.0}, "bias_tau"),
     ({"tau_acc": float("nan")}, "tau_acc"), ({"rest_bias": 1}, "rest_bias"), ({"tau_acc": "2"}, "tau_acc")],
)
def test_config_rejects_out_of_range_fields(changes, field):
    with pytest.raises(ValueError, match=f"Config.{field}"):
        preset("default", **changes)


def test_estimator_rejects_bad_arguments():
    with pytest.raises(ValueError, match="solver"):
        Estimator("default", solver="sqp")
    with pytest.raises(ValueError, match="unknown preset"):
        Estimator("fast")
    with pytest.raises(RuntimeError, match="init"):
        Estimator("default").update(**GOOD)
    with pytest.raises(ValueError, match="init needs"):
        Estimator("default").init(mag=GOOD["mag"])


@pytest.mark.parametrize("frame", ["NED", "ENU"])
def test_triad_init_recovers_a_noise_free_attitude(frame):
    cfg = preset("default", frame=frame)
    q = quat.from_euler(0.3, -0.5, 2.0)
    h = cfg.field(55.0)
    acc = quat.rotate_to_body(q, -cfg.gravity())
    mag = 44.0 * quat.rotate_to_body(q, h)  # any unit
    est = Estimator(cfg, solver="embedded").init(acc=acc, mag=mag)
    assert quat.angle(quat.error(est.quaternion, q)) < 1e-9
    assert np.allclose(est.reference_field, h)  # the dip was read from the sample


def test_ned_and_enu_runs_are_the_same_motion():
    """The frame is a parameter: one motion simulated in NED and in ENU gives
    estimates related by the fixed NED → ENU rotation."""
    def rate(t):
        return np.array([0.3 * math.sin(0.7 * t), 0.2, -0.4 * math.cos(0.3 * t)])

    q_ned0 = quat.from_euler(0.2, 0.1, 0.5)
    # r_ENU = M r_NED with M = [[0,1,0],[1,0,0],[0,0,-1]]: a rotation about (1,1,0)/√2 by π.
    m = quat.from_rotvec(math.pi * np.array([1.0, 1.0, 0.0]) / math.sqrt(2))
    out = {}
    for frame, q0 in (("NED", q_ned0), ("ENU", quat.product(m, q_ned0))):
        rec = simulate(rate, lambda t: np.zeros(3), 5.0, 100.0, q0=q0, frame=frame, seed=3)
        est = Estimator(preset("default", frame=frame), solver="embedded")
        est.init(acc=rec.acc[0], mag=rec.mag[0])
        out[frame] = est.run(rec.gyr[1:], rec.acc[1:], rec.mag[1:], rec.dt)["q"]
    mapped = np.array([quat.product(m, q) for q in out["NED"]])
    assert np.abs(metrics.error_angles(mapped, out["ENU"])[0]).max() < 1e-6


def test_getters_match_the_state():
    est = Estimator("default", solver="embedded").init(acc=GOOD["acc"], mag=GOOD["mag"])
    x = est.update(**GOOD)
    assert np.array_equal(est.quaternion, x[:4]) and np.array_equal(est.acceleration, x[4:])
    assert np.allclose(quat.from_euler(*est.euler), est.quaternion) or \
        np.allclose(quat.from_euler(*est.euler), -est.quaternion)
    assert isinstance(est.config, Config)


def test_constant_bias_is_recovered():
    """A constant gyro bias (no Gauss-Markov drift) in paper-sim, no inertial
    acceleration: the observer's error after 60 s, and the rest detector off."""
    noise = Noise(bias0=(0.02, -0.015, 0.01), bias_tau=math.inf, bias_drive=0.0)
    scn = scenarios.paper_sim(init_error_deg=0.0, accel=False, noise=noise)
    est = run_epahrs(scn, "scenarios", "embedded")
    err = np.linalg.norm(est.bias - scn.recording.bias, axis=1)
    print(f"bias error after 60 s: {err[-1]:.2e} rad/s (initial {err[0]:.2e})")
    assert err[0] > 0.025
    assert err[-1] <= 3e-4  # regression guard: measured 2.4e-4 rad/s (0.9 % of the initial 0.027)


NUMERIC_FIELDS = [p.name for p in PARAMETERS if p.kind in ("real", "count") and p.name != "mag_dip_deg"]


@pytest.mark.parametrize("field", NUMERIC_FIELDS)
def test_every_numeric_config_field_refuses_nan_and_negative(field):
    for bad in (float("nan"), -1.0):
        with pytest.raises(ValueError, match=f"Config.{field}"):
            preset("default", **{field: bad})


@pytest.mark.parametrize("changes,field", [({"solve_tol": 0.0}, "solve_tol"), ({"solve_max_iter": 0}, "solve_max_iter"),
                                           ({"solve_max_iter": 2.5}, "solve_max_iter"), ({"spline_n": 3.0}, "spline_n"),
                                           ({"mag_dip_deg": 95.0}, "mag_dip_deg"), ({"g0": 0.0}, "g0")])
def test_config_rejects_more_out_of_range_fields(changes, field):
    with pytest.raises(ValueError, match=f"Config.{field}"):
        preset("default", **changes)


def test_config_methods_check_their_arguments():
    cfg = preset("default")
    with pytest.raises(ValueError, match="unknown Config field"):
        cfg.replace(mu=0.5)


def test_init_and_run_name_the_field_and_the_sample():
    est = Estimator("default", solver="embedded")
    with pytest.raises(ValueError, match="q must have 4 components"):
        est.init(q=[1, 0, 0], h=[1, 0, 0])
    with pytest.raises(ValueError, match="q is a zero vector"):
        est.init(q=[0, 0, 0, 0], h=[1, 0, 0])
    with pytest.raises(ValueError, match="h is not finite"):
        est.init(q=[1, 0, 0, 0], h=[np.inf, 0, 0])
    est.init(acc=GOOD["acc"], mag=GOOD["mag"])
    n = 8
    gyr, acc, mag = np.tile(GOOD["gyr"], (n, 1)), np.tile(GOOD["acc"], (n, 1)), np.tile(GOOD["mag"], (n, 1))
    with pytest.raises(ValueError, match=r"acc must be an \(N, 3\) array"):
        est.run(gyr, acc[:5], mag, 0.01)
    dts = np.full(n, 0.01)
    dts[5] = np.nan
    with pytest.raises(ValueError, match="sample 5: dt must be finite"):
        est.run(gyr, acc, mag, dts)
    mag[2] = [0, 0, 0]
    est.init(acc=GOOD["acc"], mag=GOOD["mag"])
    with pytest.raises(ValueError, match="sample 2: mag is a zero vector"):
        est.run(gyr, acc, mag, 0.01)
    with pytest.raises(ValueError, match="sample 2: gyr is not finite"):
        est.propagate([np.nan, 0, 0], 0.01)


def test_the_docs_presets_table_is_made_from_the_parameter_table():
    """docs/estimator.md shows the presets as `presets_table()` makes them from
    epahrs/parameters.py, so the documented defaults are the code's."""
    import os

    from epahrs.config import presets_table

    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs", "estimator.md")
    with open(path) as fh:
        assert presets_table() in fh.read()
