"""A run written as a CSV log: ``t``, every block of the model, then the signals and
outputs it declares with columns (``epahrs run``'s output, ``docs/toolkit.md``)."""

from __future__ import annotations

import numpy as np

from ..outputs import atomic_open


def csv_series(model):
    """The signals and outputs ``epahrs run`` writes: those declared with columns."""
    return tuple(item.name for item in model.signals + model.outputs if item.columns)


def csv_groups(model, write=None):
    """The column groups ``epahrs run`` writes after ``t``: ``[(name, columns)]``, each
    block (its columns) and each item of :func:`csv_series`; with ``write`` (names, as
    ``--write q,acceleration`` gives them) only those, in the model's order. An unknown
    name raises ``ValueError`` naming the known ones."""
    groups = [(b.name, list(b.columns)) for b in model.blocks] + \
        [(item.name, list(item.columns)) for item in model.signals + model.outputs if item.columns]
    if write is None:
        return groups
    known = [name for name, _ in groups]
    unknown = [name for name in write if name not in known]
    if unknown or not write:
        raise ValueError(f"--write: unknown column group(s) {', '.join(unknown) or '(none given)'}; "
                         f"model {model.name!r} writes {', '.join(known)}")
    return [(name, cols) for name, cols in groups if name in write]


def csv_header(model, write=None):
    """``t``, each block's columns (``qw,qx,qy,qz`` for the quaternion, ``NAME_i`` or
    the declared names for the others), then the columns of :func:`csv_series`; with
    ``write``, of those groups only (:func:`csv_groups`)."""
    return ["t"] + [c for _, cols in csv_groups(model, write) for c in cols]


def csv_parts(model, x, series, write=None):
    """The arrays of :func:`csv_header`'s columns after ``t``: each block's slice of
    ``x`` (N, nx) and the ``series`` (``{name: (N, size)}``) of the groups written."""
    slices = model.slices()
    return [x[:, slices[name]] if name in slices else series[name] for name, _ in csv_groups(model, write)]


#: Rows formatted at once by :func:`write_csv` (a bound on its extra memory).
CSV_CHUNK = 20_000


def write_csv(path, model, t, x, series, write=None):
    """:func:`csv_header`, then one row per sample (``%.10g``): ``t``, ``x`` and the
    ``series`` of :func:`csv_series` (``{name: (N, size)}``), of the groups in ``write``
    when given; written atomically, :data:`CSV_CHUNK` rows per formatting call."""
    header = csv_header(model, write)
    row = ",".join(["%.10g"] * len(header)) + "\n"
    parts = csv_parts(model, x, series, write)
    with atomic_open(path) as fh:
        fh.write(",".join(header) + "\n")
        for start in range(0, len(t), CSV_CHUNK):
            block = np.column_stack([t[start:start + CSV_CHUNK]] + [v[start:start + CSV_CHUNK] for v in parts])
            fh.write((row * len(block)) % tuple(block.ravel().tolist()))
