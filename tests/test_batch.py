"""The batch entry point of the C engine (one call per chunk of samples) gives what the
per-sample calls give, bit for bit, in double and in float."""

import numpy as np
import pytest

from epahrs import preset
from epahrs.evaluation.methods import make_ours
from epahrs.models.default import model
from epahrs.codegen.build import build
from epahrs.engines.runs import run_started


class PerSample:
    """An estimator without its batch entry point: ``run_started`` then runs the rule
    one ``update`` or ``propagate`` call at a time."""

    def __init__(self, est):
        self.est = est

    def __getattr__(self, name):
        if name == "run_log":
            raise AttributeError(name)
        return getattr(self.est, name)


@pytest.fixture(scope="module", params=["double", "float"])
def lib(request):
    return request.param, build(model, request.param)


def test_log_rule_in_c_equals_the_per_sample_rule(lib):
    """Jittered times, a gap, and bad samples of every kind: updated, bridged, skipped;
    the estimates, the bias signal and the whole state equal bit for bit."""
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
    cfg = preset("default", bias_gain=0.2)  # the bias observer on
    ests = [make_ours(cfg, "c", real, lib=path).init(acc=acc[0], mag=mag[0]) for _ in range(2)]
    ests[0].BATCH_CHUNK = 1001
    x_c, s_c, out_c = run_started(ests[0], t, gyr, acc, mag, signals=("bias",))
    x_p, s_p, out_p = run_started(PerSample(ests[1]), t, gyr, acc, mag, signals=("bias",))
    b_c, b_p = s_c["bias"], s_p["bias"]
    assert np.flatnonzero(out_c == 1).tolist() == np.flatnonzero(out_p == 1).tolist() == [100, 101, 700, 2000]
    assert np.flatnonzero(out_c == 2).tolist() == np.flatnonzero(out_p == 2).tolist() == [300, 2500]
    assert np.array_equal(x_c, x_p) and np.array_equal(b_c, b_p)
    assert np.abs(b_c).max() > 0  # the bias moved: the column is read
    assert bytes(ests[0].state) == bytes(ests[1].state)
