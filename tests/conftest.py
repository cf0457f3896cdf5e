import numpy as np
from hypothesis import settings
from hypothesis import strategies as st

# Numeric CasADi calls take ~0.1 ms each: no per-example deadline, fewer examples.
settings.register_profile("epahrs", max_examples=60, deadline=None)
settings.load_profile("epahrs")

finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


@st.composite
def unit_quaternions(draw):
    v = np.array([draw(finite) for _ in range(4)])
    if np.linalg.norm(v) < 1e-3:
        v = np.array([1.0, 0.0, 0.0, 0.0])
    return v / np.linalg.norm(v)


@st.composite
def vectors(draw, scale=10.0):
    return scale * np.array([draw(finite) for _ in range(3)])
