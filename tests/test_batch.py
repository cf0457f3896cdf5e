"""The batch entry points of the C engine (one call per chunk of samples) give what the
per-sample calls give, bit for bit, in double and in float."""

import numpy as np
import pytest

from epahrs import preset
from epahrs.codegen.loader import CEstimator, build
from epahrs.evaluation import bench, scenarios


@pytest.fixture(scope="module", params=["double", "float"])
def lib(request):
    return request.param, build(request.param)


def test_run_equals_update_by_update(lib):
    real, path = lib
    scn = scenarios.paper_sim()
    rec = scn.recording
    batch, single = (CEstimator("scenarios", real, lib=path).init(q=scn.q0_est, h=rec.h) for _ in range(2))
    batch.BATCH_CHUNK = 997  # several chunks
    q, a, b = batch.run(rec.gyr[1:], rec.acc[1:], rec.mag[1:], rec.dt)
    for k in range(1, len(rec.t)):
        x = single.update(rec.gyr[k], rec.acc[k], rec.mag[k], rec.dt)
        assert np.array_equal(x[:4], q[k - 1]) and np.array_equal(x[4:], a[k - 1]), k
        assert np.array_equal(single.bias, b[k - 1])
    assert bytes(batch.state) == bytes(single.state)


def test_run_stops_at_a_refused_sample_and_names_it(lib):
    real, path = lib
    scn = scenarios.paper_exp()
    rec = scn.recording
    acc = rec.acc[1:].copy()
    acc[100] = np.nan
    batch, single = (CEstimator("scenarios", real, lib=path).init(q=scn.q0_est, h=rec.h) for _ in range(2))
    with pytest.raises(ValueError, match=r"sample 100: accelerometer sample not finite"):
        batch.run(rec.gyr[1:], acc, rec.mag[1:], rec.dt)
    for k in range(100):
        single.update(rec.gyr[k + 1], acc[k], rec.mag[k + 1], rec.dt)
    assert bytes(batch.state) == bytes(single.state)


def test_log_rule_in_c_equals_the_per_sample_rule(lib):
    """Jittered times, a gap, and bad samples of every kind: updated, bridged, skipped."""
    real, path = lib
    rng = np.random.default_rng(4)
    n = 3000
    t = np.cumsum(np.full(n, 0.01) * (1 + rng.uniform(-0.05, 0.05, n)))
    t[1500:] += 0.5  # a gap
    gyr = 0.2 * rng.standard_normal((n, 3))
    acc = np.tile([0.0, 0.0, 9.81], (n, 1)) + 0.05 * rng.standard_normal((n, 3))
    mag = np.tile([0.0, 20.0, -40.0], (n, 1)) + 0.2 * rng.standard_normal((n, 3))
    acc[[100, 101, 2000]] = np.nan
    mag[700] = 0.0
    gyr[[300, 2500]] = np.inf
    cfg = preset("default")
    ests = [CEstimator(cfg, real, lib=path).init(acc=acc[0], mag=mag[0]) for _ in range(2)]
    ests[0].BATCH_CHUNK = 1001
    x_c, b_c, report_c = bench.batch_run(ests[0], t, gyr, acc, mag)
    x_p, b_p, report_p = bench.batch_run_per_sample(ests[1], t, gyr, acc, mag)
    assert report_c.bridged == report_p.bridged == [100, 101, 700, 2000]
    assert report_c.skipped == report_p.skipped == [300, 2500]
    assert np.array_equal(x_c, x_p) and np.array_equal(b_c, b_p)
    assert bytes(ests[0].state) == bytes(ests[1].state)
