"""A run written as a CSV log: ``t``, every block of the model, then the signals and
outputs it declares with columns (``epahrs run``'s output, ``docs/toolkit.md``)."""

from __future__ import annotations

import numpy as np

from ..outputs import atomic_open


def csv_series(model):
    """The signals and outputs ``epahrs run`` writes: those declared with columns."""
    return tuple(item.name for item in model.signals + model.outputs if item.columns)


def csv_header(model):
    """``t``, each block's columns (``qw,qx,qy,qz`` for the quaternion, ``NAME_i`` or
    the declared names for the others), then the columns of :func:`csv_series`."""
    return ["t"] + [c for b in model.blocks for c in b.columns] + \
        [c for item in model.signals + model.outputs if item.columns for c in item.columns]


#: Rows formatted at once by :func:`write_csv` (a bound on its extra memory).
CSV_CHUNK = 20_000


def write_csv(path, model, t, x, series):
    """:func:`csv_header`, then one row per sample (``%.10g``): ``t``, ``x`` and the
    ``series`` of :func:`csv_series` (``{name: (N, size)}``); written atomically,
    :data:`CSV_CHUNK` rows per formatting call."""
    header = csv_header(model)
    row = ",".join(["%.10g"] * len(header)) + "\n"
    parts = [x] + [series[name] for name in csv_series(model)]
    with atomic_open(path) as fh:
        fh.write(",".join(header) + "\n")
        for start in range(0, len(t), CSV_CHUNK):
            block = np.column_stack([t[start:start + CSV_CHUNK]] + [v[start:start + CSV_CHUNK] for v in parts])
            fh.write((row * len(block)) % tuple(block.ravel().tolist()))
