"""The readers under bad input, fuzzed with hypothesis: a CSV, a BROAD HDF5 trial and a
ROS 2 bag (and the logs as recorded: a BROAD MAT trial, a CSV of one sensor a row, a
``;`` CSV with a units row), truncated, with bytes changed or that are not UTF-8; a CSV with NaN, huge
values and fields of the wrong type; and files that open and are wrong inside: a BROAD
trial with one dataset or its rate bad, a bag whose database opens with messages,
stamps or types damaged. Each either reads or raises ``ValueError`` naming the file (a
line where there is one); ``epahrs run`` on it exits 0 exactly when it reads, else with
one line on stderr, and leaves no output file, partial or temporary."""

import contextlib
import functools
import io
import os
import shutil
import sqlite3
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


@functools.lru_cache(maxsize=None)
def recorded_originals():
    """Logs as recorded (docs/logs.md), as bytes: the trial as a MAT file (version 5), a
    CSV of one sensor a row, and a ``;``-separated CSV with decimal commas and a units
    row."""
    import scipy.io

    from test_logs import write_mat

    folder = tempfile.mkdtemp(prefix="epahrs_fuzz_")
    write_mat(os.path.join(folder, "trial.mat"), _trial_path(), 5)
    n = 200
    t = np.arange(n) * 0.01
    rows = ["t,sensor,x,y,z"]
    for k in range(n):
        rows += [f"{t[k]:.4f},gyr,0,0,0.1", f"{t[k] + 0.003:.4f},acc,0,0,9.81"]
        if k % 4 == 0:
            rows.append(f"{t[k] + 0.005:.4f},mag,0,20,-40")
    sheet = ["t;gyr_x;gyr_y;gyr_z;acc_x;acc_y;acc_z;mag_x;mag_y;mag_z", "ms;deg/s;deg/s;deg/s;g;g;g;uT;uT;uT"]
    sheet += [f"{10 * k};0;0;5,5;0;0;1;0;20,5;-40" for k in range(n)]
    with open(os.path.join(folder, "trial.mat"), "rb") as fh:
        mat = fh.read()
    assert scipy.io.loadmat(os.path.join(folder, "trial.mat"))["imu_gyr"].shape[1] == 3
    return {"mat": mat, "sensors": ("\n".join(rows) + "\n").encode(), "sheet": ("\n".join(sheet) + "\n").encode()}


def _trial_path():
    """The fuzzed HDF5 trial of :func:`originals`, written to a file (for the MAT copy)."""
    path = os.path.join(tempfile.mkdtemp(prefix="epahrs_fuzz_"), "trial.hdf5")
    with open(path, "wb") as fh:
        fh.write(originals()["hdf5"])
    return path


@FUZZ
@given(kind=st.sampled_from(["mat", "sensors", "sheet"]), cut=st.floats(0.0, 1.0), flips=st.integers(0, 8),
       seed=st.integers(0, 2**32 - 1))
def test_damaged_recorded_logs_are_read_or_refused_by_name(tmp_path, kind, cut, flips, seed):
    """The readers of logs as recorded, under the same damage: a MAT trial, a CSV of one
    sensor a row, a ``;`` CSV with a units row."""
    path = tmp_path / ("log.mat" if kind == "mat" else "log.csv")
    path.write_bytes(_damaged(recorded_originals()[kind], cut, flips, seed))
    got = _read(path)
    if isinstance(got, str):
        assert got.startswith((f"{path.name}:", f"{path.stem}:", f"{path}:")), got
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
    code, err = _run(path, tmp_path)
    assert (code == 0) == (not isinstance(got, str)), err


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
    code, err = _run(bag, tmp_path)
    assert (code == 0) == (not isinstance(got, str)), err


def _arrays(data):
    """The datasets and attributes of an HDF5 file given as bytes."""
    import h5py

    with h5py.File(io.BytesIO(data), "r") as f:
        return {k: np.asarray(f[k]) for k in f}, dict(f.attrs)


#: What is done to one dataset (or to the rate attribute) of a good BROAD trial.
H5_EDITS = ("nan", "inf", "huge", "zero", "drop", "truncate", "widen", "text")


def _edited(value, edit, start, length):
    """``value`` (an array) with ``edit`` over the rows from ``start`` (a fraction of its
    length) for ``length`` (a fraction); ``None``: the dataset dropped."""
    value = np.array(value, dtype=float)
    n = len(value) if value.ndim else 1
    a = int(start * n)
    rows = slice(a, a + max(1, int(length * n)))
    if edit == "drop":
        return None
    if edit == "truncate":
        return value[:a] if value.ndim else np.array([])
    if edit == "widen":
        return np.column_stack([value, value]) if value.ndim else np.array([value, value])
    if edit == "text":
        return np.array(["fast"] * n, dtype="S4")
    out = np.atleast_1d(value).copy()
    out[rows] = {"nan": np.nan, "inf": np.inf, "huge": 1e300, "zero": 0.0}[edit]
    return out if value.ndim else out[0]


@FUZZ
@given(key=st.sampled_from(["imu_gyr", "imu_acc", "imu_mag", "opt_quat", "movement", "sampling_rate"]),
       edit=st.sampled_from(H5_EDITS), start=st.floats(0.0, 1.0), length=st.floats(0.0, 1.0))
def test_a_broad_trial_that_opens_and_is_wrong_inside_is_read_or_refused(tmp_path, key, edit, start, length):
    """A good trial written again with one dataset, or its ``sampling_rate``, changed:
    every example opens in h5py, so each answer is the reader's own."""
    import h5py

    datasets, attrs = _arrays(originals()["hdf5"])
    path = tmp_path / "trial.hdf5"
    with h5py.File(path, "w") as f:
        for name, value in datasets.items():
            value = _edited(value, edit, start, length) if name == key else value
            if value is not None:
                f[name] = value
        rate = _edited(attrs["sampling_rate"], edit, start, length) if key == "sampling_rate" else attrs["sampling_rate"]
        if rate is not None:
            f.attrs["sampling_rate"] = rate
    got = _read(path)
    if isinstance(got, str):
        assert got.startswith(("trial.hdf5:", "trial:")) and "cannot read as HDF5" not in got, got
    code, err = _run(path, tmp_path)
    assert (code == 0) == (not isinstance(got, str)), err


#: What is done inside a good bag's database (``messages``, ``topics``), which still opens.
BAG_EDITS = ("flip", "truncate", "delete", "stamp", "type")


def _damage_database(db, edit, topic, start, length, seed):
    """One ``edit`` of the messages of ``topic`` (1 the IMU, 2 the magnetometer) from
    ``start`` for ``length`` (fractions of their count): bytes of their payloads
    replaced, payloads cut, rows deleted, header stamps overwritten (a seeded value:
    zero, negative, huge or the previous message's), or the topic's type changed."""
    rng = np.random.default_rng(seed)
    with contextlib.closing(sqlite3.connect(db)) as con, con:
        rows = con.execute("SELECT id, data FROM messages WHERE topic_id = ? ORDER BY id", (topic,)).fetchall()
        a = int(start * len(rows))
        chosen = rows[a:a + max(1, int(length * len(rows)))]
        if edit == "type":
            other = {1: "sensor_msgs/msg/MagneticField", 2: "sensor_msgs/msg/Imu"}[topic]
            con.execute("UPDATE topics SET type = ? WHERE id = ?", (other, topic))
        for k, (row, data) in enumerate(chosen):
            data = bytearray(data)
            if edit == "flip":
                for _ in range(1 + int(rng.integers(8))):
                    data[int(rng.integers(len(data)))] = int(rng.integers(256))
            elif edit == "truncate":
                data = data[:int(rng.integers(len(data)))]
            elif edit == "stamp":  # after the 4-byte CDR header: sec (int32), nanosec (uint32)
                sec = {0: 0, 1: -5, 2: 2**31 - 1, 3: int.from_bytes(chosen[k - 1][1][4:8], "little", signed=True)}[
                    int(rng.integers(4))]
                data[4:8] = sec.to_bytes(4, "little", signed=True)
            if edit == "delete":
                con.execute("DELETE FROM messages WHERE id = ?", (row,))
            elif edit != "type":
                con.execute("UPDATE messages SET data = ? WHERE id = ?", (bytes(data), row))


@FUZZ
@given(edit=st.sampled_from(BAG_EDITS), topic=st.sampled_from([1, 2]), start=st.floats(0.0, 1.0),
       length=st.floats(0.0, 1.0), seed=st.integers(0, 2**32 - 1))
def test_a_bag_that_opens_and_is_wrong_inside_is_read_or_refused(tmp_path, edit, topic, start, length, seed):
    """A good ROS 2 bag whose database is changed inside (it still opens): each answer
    is the reader's own, or rosbags' on a message it cannot decode, named by the bag."""
    folder, db3 = originals()["bag"]
    bag = tmp_path / "bag"
    if bag.exists():
        shutil.rmtree(bag)
    shutil.copytree(folder, bag)
    _damage_database(bag / db3, edit, topic, start, length, seed)
    got = _read(bag)
    if isinstance(got, str):
        assert got.startswith("bag:"), got
    code, err = _run(bag, tmp_path)
    assert (code == 0) == (not isinstance(got, str)), err
