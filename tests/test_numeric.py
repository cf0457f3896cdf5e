"""`symbolic.numeric.Numeric`: a Function on numpy arrays is the Function itself."""

import casadi as ca
import numpy as np
import pytest

from epahrs.symbolic.numeric import Numeric


def test_numeric_is_the_functions_own_call():
    """A column, a matrix with a structural zero, a scalar and an input left to its
    default: the same values as CasADi's call (exactly: the same evaluation)."""
    x, a, k = ca.SX.sym("x", 3), ca.SX.sym("a", 2, 2), ca.SX.sym("k")
    sparse = ca.SX(3, 3)
    sparse[0, 0], sparse[2, 1] = x[0] * k, ca.sin(x[2])
    f = ca.Function("f", [x, a, k], [ca.mtimes(a, x[:2]) + k, sparse, ca.sumsqr(x)], ["x", "a", "k"],
                    ["y", "S", "n"], {"default_in": [0, 0, 2.5]})
    rng = np.random.default_rng(1)
    num = Numeric(f)
    for _ in range(3):
        xv, av = rng.standard_normal(3), rng.standard_normal((2, 2))
        got, ref = num(x=xv, a=av), f(x=xv, a=av)
        assert got["y"].shape == (2,) and got["S"].shape == (3, 3) and got["n"].shape == ()
        for name in ("y", "S", "n"):
            assert np.array_equal(got[name], np.array(ref[name]).reshape(got[name].shape)), name
    assert num(x=xv, a=av, k=0.0)["y"].tolist() == (av @ xv[:2]).tolist()
    with pytest.raises(TypeError, match="no input"):
        num(x=xv, b=1.0)
    with pytest.raises(TypeError, match="'x' has 3 values"):
        num(x=np.ones(4))
