"""Recorded IMU logs: the BROAD benchmark's trials (HDF5 or MAT) and CSV logs.

CSV format: a header row naming the columns ``t,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,
mag_x,mag_y,mag_z`` in any order (time in s, gyro in rad/s, accelerometer in m/s²,
magnetometer in any unit, all in the sensor frame; without the three magnetometer
columns the log has none, and a row whose three are empty has none at that sample),
optionally ``qw,qx,qy,qz`` (a reference quaternion, body → N) and ``movement`` (0/1:
samples to score); one row per sample. Vendor headers with units (``Gyroscope X (deg/s)``) are read too
(:mod:`.columns`). Every reader checks what it reads and raises ``ValueError`` with the
reason.
"""

from __future__ import annotations

import csv
import io
import math
import os

import numpy as np

from . import rosbag, streams
from .columns import REFERENCE, resolve, split_unit
from .log import Log, check_log

REF_COLUMNS = tuple(REFERENCE)  #: the reference quaternion's columns, qw, qx, qy, qz


#: The arrays of a BROAD trial, and the optional one.
BROAD_ARRAYS = ("imu_gyr", "imu_acc", "imu_mag", "opt_quat", "movement")
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def broad_format(path):
    """``"hdf5"`` (BROAD's HDF5, or a MAT file of version 7.3, which is HDF5 behind a
    512-byte header), ``"mat"`` (MAT version 5, scipy.io) or ``None``, by the file's
    first bytes."""
    with open(path, "rb") as fh:
        head = fh.read(520)
    if head.startswith(HDF5_SIGNATURE) or head[512:520] == HDF5_SIGNATURE:
        return "hdf5"
    if head.startswith(b"MATLAB 5.0 MAT-file"):
        return "mat"
    return None


def read_broad(path):
    """A BROAD trial: IMU data, the optical reference and the movement mask, from the
    dataset's HDF5 file or its MAT file (the same arrays under the same names; version 5
    through ``scipy.io.loadmat``, version 7.3 through h5py, where MATLAB's arrays are
    stored transposed)."""
    fname = os.path.basename(path)
    kind = broad_format(path)
    if kind is None:
        raise ValueError(f"{fname}: cannot read as a BROAD trial (neither HDF5 nor a MAT file)")
    arrays, rate = (_broad_hdf5 if kind == "hdf5" else _broad_mat)(path, fname)
    try:
        rate = float(np.asarray(rate, dtype=float).ravel()[0])
    except (TypeError, ValueError, IndexError):
        rate = math.nan
    if not math.isfinite(rate) or rate <= 0:
        raise ValueError(f"{fname}: missing or bad sampling_rate")
    gyr, acc, mag, q_ref = (arrays[k] for k in ("imu_gyr", "imu_acc", "imu_mag", "opt_quat"))
    movement = arrays["movement"].astype(bool).ravel()
    t = np.arange(len(gyr)) / rate
    name = os.path.splitext(fname)[0]
    return check_log(Log(name, t, gyr, acc, mag, q_ref, movement, frame="ENU", pos=arrays.get("opt_pos")))


def _numbers(fname, key, value):
    try:
        return np.asarray(value, dtype=float)
    except (OSError, TypeError, ValueError) as exc:
        raise ValueError(f"{fname}: {key} is not numeric ({exc})") from None


def _missing(fname, found):
    missing = [k for k in BROAD_ARRAYS if k not in found]
    if missing:
        raise ValueError(f"{fname}: not a BROAD trial, missing {', '.join(missing)}")


def _broad_hdf5(path, fname):
    """``({name: array}, sampling rate)`` of an HDF5 file (BROAD's, or MAT 7.3: its
    arrays transposed back, the rate a dataset of its own)."""
    import h5py

    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ValueError(f"{fname}: cannot read as HDF5 ({exc})") from None
    with f:
        _missing(fname, f)
        mat = "sampling_rate" in f and "sampling_rate" not in f.attrs
        arrays = {}
        for key in BROAD_ARRAYS + ("opt_pos",):
            if key in f:
                arr = _numbers(fname, key, f[key])
                arrays[key] = arr.T if mat and arr.ndim == 2 else arr
        rate = f["sampling_rate"] if mat else f.attrs.get("sampling_rate", np.nan)
        return arrays, _numbers(fname, "sampling_rate", rate)


def _broad_mat(path, fname):
    """``({name: array}, sampling rate)`` of a MAT file of version 5."""
    import scipy.io

    try:
        data = scipy.io.loadmat(path)
    except Exception as exc:  # scipy's readers raise many types for a damaged file
        raise ValueError(f"{fname}: cannot read as a MAT file ({type(exc).__name__}: {exc})") from None
    _missing(fname, data)
    arrays = {key: _numbers(fname, key, data[key]) for key in BROAD_ARRAYS + ("opt_pos",) if key in data}
    return arrays, data.get("sampling_rate", np.nan)


def read_csv(path, frame="ENU", columns=None, units=None, strict_time=False):
    """A CSV log: a header row, then one row per sample. The columns are found from the
    header (``columns.resolve``: the project's names or a vendor's such as ``Gyroscope X
    (deg/s)``, units from their suffixes), ``columns`` and ``units`` override it; the
    values are converted to s, rad/s and m/s². ``strict_time`` as in ``log.check_log``."""
    try:
        return _read_csv(path, frame, columns, units, strict_time)
    except UnicodeDecodeError:
        raise ValueError(f"{os.path.basename(path)}: line {_first_line_not_utf8(path)} is not UTF-8 text") from None


def _first_line_not_utf8(path):
    """The number of the first line of ``path`` that is not UTF-8."""
    with open(path, "rb") as fh:
        for i, line in enumerate(fh, start=1):
            try:
                line.decode("utf-8")
            except UnicodeDecodeError:
                return i
    return None


def _number(text):
    try:
        float(text)
        return True
    except ValueError:
        return False


def csv_dialect(first, second, third=""):
    """``(delimiter, decimal comma, units row)`` of a CSV log from its first lines: a
    header with ``;`` and no ``,`` is ``;``-separated, and then a ``,`` in the first row
    of numbers is its decimal point; a second line with a field and no number in any is
    a row of units under the header (``s;deg/s;...``)."""
    delimiter = ";" if ";" in first and "," not in first else ","
    fields = [f.strip() for f in second.split(delimiter)]
    unit_row = any(fields) and not any(f and _number(f.replace(",", ".")) for f in fields)
    comma = delimiter == ";" and "," in (third if unit_row else second)
    return delimiter, comma, unit_row


def _read_csv(path, frame, columns, units, strict_time):
    name = os.path.splitext(os.path.basename(path))[0]
    fname = os.path.basename(path)
    with open(path, newline="", encoding="utf-8") as fh:
        first, second, third = fh.readline(), fh.readline(), fh.readline()
        if not first.strip():
            raise ValueError(f"{fname}: empty file")
        delimiter, comma, unit_row = csv_dialect(first, second, third)
        header = [h.strip() for h in next(csv.reader([first], delimiter=delimiter))]
        if unit_row:  # a units row: each column's unit as if in its name, "gyr_x (deg/s)"
            row = [u.strip() for u in next(csv.reader([second], delimiter=delimiter))]
            header = [f"{h} ({u})" if u and h and split_unit(h)[1] is None else h
                      for h, u in zip(header, row + [""] * (len(header) - len(row)))]
        index, factors = resolve(header, columns, units, fname)
        skip = 2 if unit_row else 1
        fh.seek(0)
        for _ in range(skip):
            fh.readline()
        text = fh.read().replace(",", ".") if comma else None
        try:  # numpy's C parser; empty fields or a bad line fall back to the checks below
            data = np.loadtxt(io.StringIO(text) if comma else fh, delimiter=delimiter, ndmin=2, dtype=float)
        except ValueError:
            data = None
    if data is None:
        data = _read_rows(path, len(header), fname, delimiter, comma, skip)
    elif data.size and data.shape[1] != len(header):
        raise ValueError(f"{fname}: the rows have {data.shape[1]} fields, the header {len(header)}")
    data = data.reshape(-1, len(header))

    def cols(names, factor=1.0):
        """The columns ``names``: a view of ``data`` when they are adjacent and in order
        (a long log is not copied), scaled in place by ``factor``."""
        first = index[names[0]]
        if [index[c] for c in names] == list(range(first, first + len(names))):
            out = data[:, first:first + len(names)]
        else:
            out = np.column_stack([data[:, index[c]] for c in names])
        if factor != 1.0:
            out *= factor
        return out

    axes = ("_x", "_y", "_z")
    q_ref = cols(REF_COLUMNS) if all(c in index for c in REF_COLUMNS) else None
    movement = data[:, index["movement"]].astype(bool) if "movement" in index else None
    mag = cols([f"mag{a}" for a in axes]) if "mag_x" in index else np.full((len(data), 3), np.nan)  # none: 6D
    return check_log(Log(name, data[:, index["t"]] * factors["t"], cols([f"gyr{a}" for a in axes], factors["gyr"]),
                         cols([f"acc{a}" for a in axes], factors["acc"]), mag, q_ref, movement, frame=frame),
                     strict_time)


def stream_csv(chunks, name="stdin", columns=None, units=None, warn=None):
    """A CSV stream as it comes (``epahrs run --input -``): ``chunks`` an iterator of text
    as it arrives, cut anywhere (a header line first, as in a file: :func:`read_csv`'s
    columns and units; then one sample a line). Yields, for each chunk's whole lines,
    ``(t, gyr, acc, mag)``: (m,) and (m, 3) arrays in s, rad/s and m/s² (``mag`` three
    NaN where the row has none, or no magnetometer columns). A line of the wrong width,
    with a field that is not a number, or a time that is not finite is given to
    ``warn("NAME: line N: ...")`` and skipped."""
    warn = warn or print
    header, number = None, 0
    axes = ("x", "y", "z")

    def batch(lines):
        """The samples of whole ``lines`` (each bad one warned of and skipped), or None."""
        nonlocal number
        rows = []
        for line in lines:
            number += 1
            fields = line.strip().split(",")
            if fields == [""]:
                continue
            if len(fields) != len(header):
                warn(f"{name}: line {number}: {len(fields)} fields, the header {len(header)}; skipped")
                continue
            try:
                row = [float(v) if v.strip() else math.nan for v in fields]
            except ValueError:
                warn(f"{name}: line {number}: a field that is not a number; skipped")
                continue
            if not math.isfinite(row[index["t"]]):
                warn(f"{name}: line {number}: the time is not a number; skipped")
                continue
            rows.append(row)
        if not rows:
            return None
        data = np.array(rows)
        gyr, acc = (data[:, [index[f"{s}_{a}"] for a in axes]] * factors[s] for s in ("gyr", "acc"))
        mag = data[:, [index[f"mag_{a}"] for a in axes]] if "mag_x" in index else np.full((len(data), 3), np.nan)
        return data[:, index["t"]] * factors["t"], gyr, acc, mag

    tail = ""
    for chunk in chunks:
        lines = (tail + chunk).split("\n")
        tail = lines.pop()
        if header is None:
            if not lines:
                continue
            number += 1
            header = [h.strip() for h in next(csv.reader([lines.pop(0)]))]
            index, factors = resolve(header, columns, units, name)
        samples = batch(lines)
        if samples is not None:
            yield samples
    if header is None:
        raise ValueError(f"{name}: no header line (the first line names the columns, as in a CSV file)")
    samples = batch([tail]) if tail.strip() else None  # a last line without its newline
    if samples is not None:
        yield samples


def _read_rows(path, width, fname, delimiter=",", comma=False, skip=1):
    """The rows after the header (and a units row: ``skip`` lines), field by field: an
    empty field is NaN; a line of the wrong width or with a field that is not a number
    is refused by its number."""
    rows = []
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh, delimiter=delimiter)
        for _ in range(skip):
            next(reader)
        for i, row in enumerate(reader, start=skip + 1):
            if not row:
                continue
            if len(row) != width:
                raise ValueError(f"{fname}: line {i} has {len(row)} fields, the header {width}")
            try:
                rows.append([float(v.replace(",", ".") if comma else v) if v.strip() else math.nan for v in row])
            except ValueError:
                raise ValueError(f"{fname}: line {i} has a field that is not a number") from None
    return np.array(rows, dtype=float)


def read_log(path, fmt=None, frame="ENU", columns=None, units=None, topics=None, strict_time=False):
    """Read ``path`` as ``fmt`` (``"broad"``, ``"csv"`` (of one sample a row, or of one
    sensor a row: ``data.streams``), ``"bag"``, a ROS 1 or ROS 2 bag, or ``"streams"``, a
    folder of one CSV file per sensor; default: by extension, a folder that is not a
    bag is ``streams``); ``columns`` and ``units`` as in :func:`read_csv`, ``topics``
    as in ``rosbag.read_bag``; ``strict_time``: refuse a repeated stamp or one that goes
    back (``log.check_log``) rather than tidy them."""
    if not os.path.exists(path):
        raise ValueError(f"{path}: no such file")
    if fmt is None:
        ext = os.path.splitext(os.path.normpath(path))[1].lower()
        fmt = "bag" if rosbag.is_bag(path) else {".hdf5": "broad", ".h5": "broad", ".mat": "broad",
                                                 ".csv": "csv"}.get(ext)
        if fmt is None and os.path.isdir(path):
            fmt = "streams"
    if fmt == "streams":  # a folder of one CSV file per sensor
        if not os.path.isdir(path):
            raise ValueError(f"{path}: --format streams reads a folder of one CSV file per sensor")
        return streams.merge_streams(os.path.basename(os.path.normpath(path)), streams.read_sensor_folder(path, units),
                                     frame, strict_time)
    if fmt == "csv" and os.path.isfile(path) and _has_sensor_column(path):  # one sensor a row
        name = os.path.splitext(os.path.basename(path))[0]
        return streams.merge_streams(name, streams.read_sensor_rows(path, units), frame, strict_time)
        if fmt is None:
            raise ValueError(f"{path}: cannot tell the format from the extension {ext or '(none)'}; "
                             "give --format broad, csv or bag")
    if fmt == "bag":
        return rosbag.read_bag(path, topics, frame, strict_time)
    if not os.path.isfile(path):
        raise ValueError(f"{path}: not a file")
    if fmt == "broad":
        return read_broad(path)
    if fmt == "csv":
        return read_csv(path, frame, columns, units, strict_time)
    raise ValueError(f"unknown format {fmt!r}: use broad, csv, bag or streams")


def _has_sensor_column(path):
    """The CSV's header names a ``sensor`` column (a log of one sensor a row)."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            return "sensor" in [h.strip().lower() for h in next(csv.reader(fh), [])]
    except UnicodeDecodeError:
        return False


def resample(log, k):
    """``log`` at ``1/k`` of its rate: each block of ``k`` consecutive samples becomes
    one, the gyro, accelerometer and magnetometer their block means (the gyro's mean
    rate over the block: its integral divided by the block's length, for uniform
    sampling), the time, the references and the movement flag those of the block's last
    sample. A trailing partial block is dropped; ``k = 1`` returns ``log``."""
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"resample factor must be an integer >= 1, got {k!r}")
    if k == 1:
        return log
    n = len(log) // k
    if n < 2:
        raise ValueError(f"{log.name}: {len(log)} samples are too few to resample by {k}")
    last = np.arange(n) * k + k - 1

    def mean(arr):
        return arr[:n * k].reshape(n, k, 3).mean(axis=1)

    return Log(f"{log.name}", log.t[last], mean(log.gyr), mean(log.acc), mean(log.mag),
               None if log.q_ref is None else log.q_ref[last],
               None if log.movement is None else log.movement[last], frame=log.frame,
               pos=None if log.pos is None else log.pos[last])


def magnetometer_mode(log):
    """``9D`` (a magnetometer at every sample), ``9D, magnetometer at P % of the
    samples`` or ``6D (no magnetometer)``."""
    present = log.mag_present
    if present.all():
        return "9D"
    if not present.any():
        return "6D (no magnetometer)"
    return f"9D, magnetometer at {100 * present.mean():.3g} % of the samples"


def broad_trials(directory):
    """The BROAD trial files in ``directory``, sorted: its ``.hdf5`` files and its
    ``.mat`` files (a trial in both read from its HDF5: the same arrays)."""
    if not os.path.isdir(directory):
        raise ValueError(f"{directory}: no such folder")
    names = os.listdir(directory)
    hdf5 = {os.path.splitext(f)[0] for f in names if f.endswith(".hdf5")}
    files = sorted(os.path.join(directory, f) for f in names
                   if f.endswith(".hdf5") or (f.endswith(".mat") and os.path.splitext(f)[0] not in hdf5))
    if not files:
        raise ValueError(f"{directory}: no .hdf5 or .mat trials")
    return files


def trial_formats(paths):
    """What :func:`broad_trials` found, for a user: ``"8 HDF5"``, ``"5 HDF5, 3 MAT"``."""
    mat = sum(p.endswith(".mat") for p in paths)
    return ", ".join(f"{n} {kind}" for n, kind in ((len(paths) - mat, "HDF5"), (mat, "MAT")) if n)


def group_of(name):
    """``"undisturbed"`` or ``"disturbed"`` from a BROAD trial's name."""
    return "disturbed" if "_disturbed_" in name else "undisturbed"
