"""Rate independence: the corrections of eq. 19 are time constants in seconds, so the
same tilt or heading step recovers with the same time constant at 50, 100, 200 and
400 Hz, and with a jittery or gappy clock."""

import math

import numpy as np
import pytest

from epahrs import preset
from epahrs.data.log import Log
from epahrs.data import readers
from epahrs.evaluation import metrics
from epahrs.evaluation.methods import make_ours
from epahrs.symbolic import quaternion as quat
from epahrs.symbolic.scalar import MAX_STEPS_PER_TAU
from reference.dynamics import nominal_problem_function, runtime_vector

RATES = (50.0, 100.0, 200.0, 400.0)
Q_TRUE = quat.from_euler(0.2, -0.1, 0.7)
G = np.array([0.0, 0.0, 9.81])  # NED
H = np.array([math.cos(math.radians(60)), 0.0, math.sin(math.radians(60))])


def step_response(config, error, times, part, mag_every=1):
    """The estimate's ``part`` error (deg: ``"inclination"`` or ``"heading"``, the BROAD
    split) at ``times`` (s, increasing, from 0) after a start off the resting truth by
    the rotation vector ``error`` (in N), sensors noise-free; the magnetometer at every
    ``mag_every``-th sample only (``mag`` NULL between)."""
    est = make_ours(config, "c", "double").init(q=quat.product(quat.from_rotvec(error), Q_TRUE), h=H)
    acc, mag = quat.rotate_to_body(Q_TRUE, -G), quat.rotate_to_body(Q_TRUE, H)
    qs = [est.quaternion] + [est.update(np.zeros(3), acc, mag if k % mag_every == 0 else None, dt)[:4]
                             for k, dt in enumerate(np.diff(times), start=1)]
    _, incl, head = metrics.error_angles(np.array(qs), np.tile(Q_TRUE, (len(qs), 1)))
    return incl if part == "inclination" else head


def time_constant(times, err):
    """When the error first falls to 1/e of its start (linear interpolation)."""
    target = err[0] / math.e
    k = int(np.argmax(err <= target))
    assert k > 0, "never fell to 1/e"
    return float(np.interp(target, [err[k], err[k - 1]], [times[k], times[k - 1]]))


def clock(rate, duration, kind, seed=0):
    """Sample times: uniform, with ±5 % jitter, or uniform with 10 % of samples dropped."""
    rng = np.random.default_rng(seed)
    n = int(duration * rate)
    dt = np.full(n, 1 / rate)
    if kind == "jitter":
        dt *= 1 + rng.uniform(-0.05, 0.05, n)
    elif kind == "gaps":
        keep = np.flatnonzero(rng.random(n) >= 0.1)
        return np.concatenate([[0.0], (keep + 1) / rate])
    return np.concatenate([[0.0], np.cumsum(dt)])


#: Tilt (about north) and heading (about down) steps: the rotation, the time constant
#: that corrects it, the error measured, the seconds simulated.
STEPS = {
    "tilt": (np.radians([2.0, 0.0, 0.0]), "tau_acc", "inclination", 8.0),
    "heading": (np.radians([0.0, 0.0, 5.0]), "tau_mag", "heading", 30.0),
}


def corrections_only(**changes):
    """The corrections alone (no start-up ramp, bias or low-pass), so the measured time
    constant is the config's."""
    return preset("default", frame="NED", start_time=0.0, rest_bias=False, acc_lowpass_tau=math.inf, **changes)


@pytest.mark.parametrize("step", sorted(STEPS))
def test_step_time_constant_is_the_configs_at_every_rate(step):
    error, tau_name, part, duration = STEPS[step]
    cfg = corrections_only(tau_mag=5.0) if step == "heading" else corrections_only()
    tau = getattr(cfg, tau_name)
    measured = {}
    for rate in RATES:
        times = clock(rate, duration, "uniform")
        measured[rate] = time_constant(times, step_response(cfg, error, times, part))
    print(f"{step}: {tau_name} = {tau} s, measured {measured}")
    for rate, t in measured.items():
        assert t == pytest.approx(tau, rel=0.05), rate
    assert max(measured.values()) <= 1.05 * min(measured.values())


@pytest.mark.parametrize("every", [10, 37])
def test_a_slower_magnetometer_keeps_the_heading_time_constant(every):
    """The magnetometer at every 10th (37th) sample, none between (DESIGN §13): the
    heading correction made once after Δt_m is the continuous one over Δt_m, so the
    heading step still falls to 1/e after τ_mag, to the sample spacing of the
    magnetometer (0.1 s, 0.37 s at 100 Hz); without that weighting it would take
    ``every`` times as long."""
    error, _, part, duration = STEPS["heading"]
    cfg = corrections_only(tau_mag=5.0)
    times = clock(100.0, duration, "uniform")
    t_every = time_constant(times, step_response(cfg, error, times, part, mag_every=every))
    print(f"magnetometer every {every}: {t_every:.4f} s against tau_mag 5 s")
    assert abs(t_every - 5.0) <= 0.01 * every + 0.05


@pytest.mark.parametrize("kind", ["jitter", "gaps"])
def test_jitter_and_gaps_keep_the_time_constant(kind):
    error, _, part, duration = STEPS["tilt"]
    cfg = corrections_only()
    uniform = clock(100.0, duration, "uniform")
    irregular = clock(100.0, duration, kind)
    t_uniform = time_constant(uniform, step_response(cfg, error, uniform, part))
    t_irregular = time_constant(irregular, step_response(cfg, error, irregular, part))
    print(f"{kind}: {t_irregular:.4f} s against {t_uniform:.4f} s")
    assert t_irregular == pytest.approx(t_uniform, rel=0.05)


def test_default_preset_responds_alike_at_every_rate():
    """The default preset whole (start-up ramp off): its tilt step, low-pass in N and
    all, falls to 1/e at the same time at every rate."""
    cfg = preset("default", frame="NED", start_time=0.0, rest_bias=False)
    error, _, part, duration = STEPS["tilt"]
    measured = []
    for rate in RATES:
        times = clock(rate, duration, "uniform")
        measured.append(time_constant(times, step_response(cfg, error, times, part)))
    print(f"default preset, tilt: {measured}")
    assert max(measured) <= 1.05 * min(measured)


def test_per_sample_weight_gives_the_decay():
    """The weight of a correction, ``A = (e^(Δt/τ) − 1)/4``, keeps ``e^(−Δt/τ)`` of a
    small error per sample, ``¼/(A + ¼)``: for time constants from 1 ms to 100 s, exact
    to rounding while ``Δt ≤ τ`` and to 1e-8 up to ``Δt = 16 τ``, where it stops."""
    for tau in (1e-4, 1e-3, 0.05, 2.0, 100.0):
        for dt in (1 / 400, 1 / 50):
            cfg = preset("default", tau_acc=tau)
            w = np.array(nominal_problem_function()(dt, runtime_vector(cfg, H))).ravel()
            kept = 0.25 / (w[0] + 0.25)
            expected = math.exp(-min(dt / tau, MAX_STEPS_PER_TAU))
            assert kept == pytest.approx(expected, rel=1e-14 if dt <= tau else 1e-8, abs=0), (tau, dt)


def test_resample_averages_blocks():
    t = np.arange(12) * 0.01
    rng = np.random.default_rng(1)
    log = Log("x", t, rng.standard_normal((12, 3)), rng.standard_normal((12, 3)) + [0, 0, 9.81],
                   rng.standard_normal((12, 3)), q_ref=rng.standard_normal((12, 4)), movement=np.arange(12) % 2 == 0)
    low = readers.resample(log, 3)
    assert len(low) == 4 and np.allclose(low.t, t[2::3])
    assert np.allclose(low.gyr[1], log.gyr[3:6].mean(axis=0)) and np.allclose(low.q_ref, log.q_ref[2::3])
    assert np.array_equal(low.movement, log.movement[2::3])
    assert readers.resample(log, 1) is log
    with pytest.raises(ValueError, match="integer >= 1"):
        readers.resample(log, 0)
