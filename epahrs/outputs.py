"""Output files written whole or not at all: a temporary file in the target folder,
renamed over the target once complete (so an interrupted or failed write leaves
neither a partial file nor a stray temporary)."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile


def check_writable(path, make_dirs=False):
    """``ValueError`` now, before a long job, if ``path`` cannot be written: ``path`` a
    folder, its folder missing (or, with ``make_dirs``, its nearest existing ancestor
    not a folder) or not writable."""
    if os.path.isdir(path):
        raise ValueError(f"{path}: is a folder, not a file")
    directory = os.path.dirname(os.path.abspath(path))
    if make_dirs:
        while not os.path.exists(directory):
            directory = os.path.dirname(directory)
    if not os.path.isdir(directory):
        raise ValueError(f"{path}: {directory} is not a folder" if os.path.exists(directory)
                         else f"{path}: folder {directory} does not exist")
    if not os.access(directory, os.W_OK):
        raise ValueError(f"{path}: folder {directory} is not writable")


@contextlib.contextmanager
def atomic_open(path, mode="w", make_dirs=False):
    """``open``-like context manager writing ``path`` atomically."""
    directory = os.path.dirname(os.path.abspath(path))
    if make_dirs:
        os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".epahrs_", suffix=os.path.splitext(path)[1], dir=directory)
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def save_figure(fig, path):
    """``fig.savefig`` through :func:`atomic_open` (the format from the extension)."""
    with atomic_open(path, "wb", make_dirs=True) as fh:
        fig.savefig(fh, dpi=90, format=os.path.splitext(path)[1].lstrip(".") or "png")


def write_json(results, path):
    """``results`` as JSON at ``path`` (folders created), written atomically."""
    with atomic_open(path, make_dirs=True) as fh:
        json.dump(results, fh, indent=2)
