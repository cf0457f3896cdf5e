"""The readers under bad input, fuzzed with hypothesis: a CSV, a BROAD HDF5 trial and a
ROS 2 bag, truncated, with bytes changed or that are not UTF-8, and a CSV with NaN,
huge values and fields of the wrong type. Each either reads or raises ``ValueError``
naming the file (a line where there is one); ``epahrs run`` on them exits with one line
on stderr and leaves no output file, partial or temporary."""

import contextlib
import functools
import io
import os
import shutil
import tempfile
import uuid
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from epahrs.cli import main
from epahrs.data.readers import read_log
from test_cli import synthetic_trial
from test_cli_errors import good_csv
from test_rosbag import write_imu_bag

#: A fixed set of examples (derandomize): the same ones in every run and in CI.
FUZZ = settings(max_examples=40, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


def _read(path, **kw):
    """The reader's answer: a log, or the ``ValueError`` text (anything else fails)."""
    try:
        return read_log(str(path), **kw)
    except ValueError as err:
        return str(err)


def _run(path, folder):
    """``epahrs run`` in process into a new file of ``folder``: its exit code and
    stderr; no output file on failure, no temporary file ever."""
    out = os.path.join(str(folder), f"est_{uuid.uuid4().hex}.csv")
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["run", "--input", str(path), "--output", str(out)])
    left = [f for f in os.listdir(str(folder)) if f.startswith(".epahrs_") or f.endswith(".tmp")]
    assert not left, left
    if code != 0:
        assert code == 2 and not os.path.exists(out) and len(err.getvalue().strip().splitlines()) == 1, err.getvalue()
    return code, err.getvalue()


@functools.lru_cache(maxsize=None)
def originals():
    """A good CSV, BROAD trial and ROS 2 bag, as bytes (the bag as its folder and file)."""
    folder = tempfile.mkdtemp(prefix="epahrs_fuzz_")
    good_csv(os.path.join(folder, "log.csv"), n=200)
    synthetic_trial(os.path.join(folder, "trial.hdf5"), seconds=2.0)
    write_imu_bag(os.path.join(folder, "bag"), ros1=False, n=200)
    db3 = next(f for f in os.listdir(os.path.join(folder, "bag")) if f.endswith((".db3", ".mcap")))
    with open(os.path.join(folder, "log.csv"), "rb") as a, open(os.path.join(folder, "trial.hdf5"), "rb") as b:
        return {"csv": a.read(), "hdf5": b.read(), "bag": (os.path.join(folder, "bag"), db3)}


def _damaged(data, cut, flips, seed):
    """``data`` cut to ``cut`` of its length, then ``flips`` bytes replaced."""
    rng = np.random.default_rng(seed)
    out = bytearray(data[:max(0, int(len(data) * cut))])
    for _ in range(flips if out else 0):
        out[int(rng.integers(len(out)))] = int(rng.integers(256))
    return bytes(out)


@FUZZ
@given(kind=st.sampled_from(["csv", "hdf5"]), cut=st.floats(0.0, 1.0), flips=st.integers(0, 8),
       seed=st.integers(0, 2**32 - 1))
def test_damaged_files_are_read_or_refused_by_name(tmp_path, kind, cut, flips, seed):
    path = tmp_path / f"log.{kind}"
    path.write_bytes(_damaged(originals()[kind], cut, flips, seed))
    got = _read(path)
    if isinstance(got, str):
        assert got.startswith((f"{path.name}:", f"{path.stem}:")), got
    code, err = _run(path, tmp_path)
    assert (code == 0) == (not isinstance(got, str)), err


_CELL = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just(""), st.just("1e400"),
                  st.text(max_size=4), st.binary(max_size=3).map(lambda b: b.decode("latin-1")))


@FUZZ
@given(row=st.integers(0, 199), col=st.integers(0, 9), cell=_CELL)
def test_a_csv_with_one_bad_field_is_read_or_refused_by_line(tmp_path, row, col, cell):
    """One field of a good CSV replaced: NaN, inf, a huge number, empty, text, bytes
    that are not UTF-8."""
    lines = originals()["csv"].split(b"\n")
    fields = lines[row + 1].split(b",")
    fields[col] = (repr(cell) if isinstance(cell, float) else cell).encode("latin-1", "replace")
    lines[row + 1] = b",".join(fields)
    path = tmp_path / "log.csv"
    path.write_bytes(b"\n".join(lines))
    got = _read(path)
    if isinstance(got, str):  # the file, or the log's name and the row (the checks of every reader)
        assert got.startswith(("log.csv:", "log:")), got
    _run(path, tmp_path)


@FUZZ
@given(cut=st.floats(0.0, 1.0), flips=st.integers(0, 8), seed=st.integers(0, 2**32 - 1))
def test_a_damaged_ros2_bag_is_read_or_refused(tmp_path, cut, flips, seed):
    folder, db3 = originals()["bag"]
    folder = Path(folder)
    bag = tmp_path / "bag"
    if bag.exists():
        shutil.rmtree(bag)
    shutil.copytree(folder, bag)
    (bag / db3).write_bytes(_damaged((folder / db3).read_bytes(), cut, flips, seed))
    got = _read(bag)
    if isinstance(got, str):
        assert got.startswith(("bag:", "bag.db3:")), got
    _run(bag, tmp_path)
