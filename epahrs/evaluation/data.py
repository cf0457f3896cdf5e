"""Recorded IMU logs: the BROAD benchmark's HDF5 trials and CSV logs.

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
import dataclasses
import math
import os
import zlib

import numpy as np

from . import rosbag
from .columns import REFERENCE, resolve
from .log import Log, check_log

REF_COLUMNS = tuple(REFERENCE)  #: the reference quaternion's columns, qw, qx, qy, qz


def read_broad(path):
    """A BROAD trial (HDF5): IMU data, the optical reference and the movement mask."""
    import h5py

    name = os.path.splitext(os.path.basename(path))[0]
    fname = os.path.basename(path)
    try:
        with h5py.File(path, "r") as f:
            missing = [k for k in ("imu_gyr", "imu_acc", "imu_mag", "opt_quat", "movement") if k not in f]
            if missing:
                raise ValueError(f"{fname}: not a BROAD trial, missing {', '.join(missing)}")
            rate = float(np.asarray(f.attrs.get("sampling_rate", np.nan)).ravel()[0])
            gyr, acc, mag = (np.asarray(f[k], dtype=float) for k in ("imu_gyr", "imu_acc", "imu_mag"))
            q_ref = np.asarray(f["opt_quat"], dtype=float)
            movement = np.asarray(f["movement"]).astype(bool).ravel()
            pos = np.asarray(f["opt_pos"], dtype=float) if "opt_pos" in f else None
    except OSError as exc:
        raise ValueError(f"{fname}: cannot read as HDF5 ({exc})") from None
    if not math.isfinite(rate) or rate <= 0:
        raise ValueError(f"{fname}: missing or bad sampling_rate attribute")
    t = np.arange(len(gyr)) / rate
    return check_log(Log(name, t, gyr, acc, mag, q_ref, movement, frame="ENU", pos=pos))


def read_csv(path, frame="ENU", columns=None, units=None):
    """A CSV log: a header row, then one row per sample. The columns are found from the
    header (``columns.resolve``: the project's names or a vendor's such as ``Gyroscope X
    (deg/s)``, units from their suffixes), ``columns`` and ``units`` override it; the
    values are converted to s, rad/s and m/s²."""
    try:
        return _read_csv(path, frame, columns, units)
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


def _read_csv(path, frame, columns, units):
    name = os.path.splitext(os.path.basename(path))[0]
    fname = os.path.basename(path)
    with open(path, newline="", encoding="utf-8") as fh:
        try:
            header = [h.strip() for h in next(csv.reader(fh))]
        except StopIteration:
            raise ValueError(f"{fname}: empty file") from None
        index, factors = resolve(header, columns, units, fname)
        try:  # numpy's C parser; empty fields or a bad line fall back to the checks below
            data = np.loadtxt(fh, delimiter=",", ndmin=2, dtype=float)
        except ValueError:
            data = None
    if data is None:
        data = _read_rows(path, len(header), fname)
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
                         cols([f"acc{a}" for a in axes], factors["acc"]), mag, q_ref, movement, frame=frame))


def _read_rows(path, width, fname):
    """The rows after the header, field by field: an empty field is NaN; a line of the
    wrong width or with a field that is not a number is refused by its number."""
    rows = []
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        next(reader)
        for i, row in enumerate(reader, start=2):
            if not row:
                continue
            if len(row) != width:
                raise ValueError(f"{fname}: line {i} has {len(row)} fields, the header {width}")
            try:
                rows.append([float(v) if v.strip() else math.nan for v in row])
            except ValueError:
                raise ValueError(f"{fname}: line {i} has a field that is not a number") from None
    return np.array(rows, dtype=float)


def read_log(path, fmt=None, frame="ENU", columns=None, units=None, topics=None):
    """Read ``path`` as ``fmt`` (``"broad"``, ``"csv"`` or ``"bag"``, a ROS 1 or ROS 2 bag;
    default: by extension); ``columns`` and ``units`` as in :func:`read_csv`, ``topics``
    as in ``rosbag.read_bag``."""
    if not os.path.exists(path):
        raise ValueError(f"{path}: no such file")
    if fmt is None:
        ext = os.path.splitext(os.path.normpath(path))[1].lower()
        fmt = "bag" if rosbag.is_bag(path) else {".hdf5": "broad", ".h5": "broad", ".csv": "csv"}.get(ext)
        if fmt is None:
            raise ValueError(f"{path}: cannot tell the format from the extension {ext or '(none)'}; "
                             "give --format broad, csv or bag")
    if fmt == "bag":
        return rosbag.read_bag(path, topics, frame)
    if not os.path.isfile(path):
        raise ValueError(f"{path}: not a file")
    if fmt == "broad":
        return read_broad(path)
    if fmt == "csv":
        return read_csv(path, frame, columns, units)
    raise ValueError(f"unknown format {fmt!r}: use broad, csv or bag")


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


#: ``--perturb`` cases (``perturb``): what each does to a log's magnetometer. Cases
#: joined by ``+`` are applied in turn (``dipole:1+attach:0.5``).
PERTURBATIONS = {"nomag": "no magnetometer (NaN everywhere)",
                 "magrate:M": "the magnetometer at every M-th sample only, NaN between",
                 "hardiron:FRAC": "a hard-iron offset of FRAC x the median field norm, its direction fixed per trial",
                 "dipole:S": "a magnet fixed in N 0.3 m beside the centre of the path (opt_pos), its field S x the "
                             "median norm at the closest approach",
                 "attach:S": "a magnet attached to the sensor, a field of S x the median norm fixed in the body "
                             "frame, put on 5 s before the movement and taken off 5 s after it"}
#: The magnetic disturbances that ``bench --perturb magnetic`` runs (``docs/benchmarks.md``,
#: "Calibration that does no harm"): a dipole, an attached magnet and the two together,
#: each at three strengths over the median norm.
MAGNETIC_CASES = ("dipole:0.3", "dipole:1", "dipole:3", "attach:0.2", "attach:0.5", "attach:2",
                  "dipole:0.3+attach:0.2", "dipole:1+attach:0.5", "dipole:3+attach:2")
#: Where ``dipole`` puts its magnet: this far from the centre of the path, m, in the
#: horizontal plane through it (DESIGN §13; the distance of issue 35's trial-16 case).
DIPOLE_DISTANCE = 0.3
#: ``attach`` puts its magnet on this long before the first movement sample and takes it
#: off this long after the last, s (both in the trials' rests), each over ``ATTACH_RAMP``.
ATTACH_MARGIN, ATTACH_RAMP = 5.0, 0.5


def perturbation_cases(spec):
    """The cases of a ``--perturb`` value: ``CASE[,CASE...]``, ``magnetic`` for
    :data:`MAGNETIC_CASES`; ``None``: one case, the log as it is."""
    if spec is None:
        return [None]
    cases = []
    for case in str(spec).split(","):
        case = case.strip()
        cases += list(MAGNETIC_CASES) if case == "magnetic" else [case] if case else []
    if not cases:
        raise ValueError(f"--perturb {spec!r}: no case given")
    return cases


def perturb(log, spec):
    """``log`` with its magnetometer perturbed as ``spec`` says (:data:`PERTURBATIONS`,
    cases joined by ``+`` in turn, each strength a fraction of the log's median field
    norm; ``None``: as it is). Directions are drawn from the trial's name and the kind of
    case, so each trial keeps its own across runs and rates."""
    if spec is None:
        return log
    norm = float(np.nanmedian(np.linalg.norm(log.mag, axis=1))) if log.mag_present.any() else 0.0
    for case in str(spec).split("+"):
        log = dataclasses.replace(log, mag=_perturbed(log, case.strip(), spec, norm))
    return log


def _perturbed(log, case, spec, norm):
    """``log``'s magnetometer with one case of ``spec`` added, its strengths fractions
    of ``norm`` (the log's own median norm, before any case)."""
    kind, _, arg = case.partition(":")
    mag = log.mag.copy()
    number = _is_number(arg) and float(arg) >= 0
    if kind == "nomag" and not arg:
        mag[:] = np.nan
    elif kind == "magrate" and arg.isdigit() and int(arg) >= 1:
        mag[np.arange(len(log)) % int(arg) != 0] = np.nan
    elif kind in ("hardiron", "dipole", "attach") and number:
        rng = np.random.default_rng(zlib.crc32(log.name.encode()) + {"hardiron": 0, "dipole": 1, "attach": 2}[kind])
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        level = float(arg) * norm
        if kind == "hardiron":
            mag += level * direction
        elif kind == "dipole":
            mag += level * dipole_field(log, direction, rng.uniform(0, 2 * np.pi))
        else:
            mag += level * attach_profile(log)[:, None] * direction
    else:
        raise ValueError(f"--perturb {spec!r}: use one of {', '.join(PERTURBATIONS)}, or several joined by + "
                         "(M an integer >= 1, FRAC and S >= 0)")
    return mag


def _filled(rows):
    """``rows`` (N, k) with its NaN rows filled by the nearest finite row before (the
    first finite row at the start)."""
    ok = ~np.isnan(rows).any(axis=1)
    if not ok.any():
        raise ValueError("no finite reference row to place a disturbance with")
    index = np.maximum.accumulate(np.where(ok, np.arange(len(rows)), 0))
    index[:np.argmax(ok)] = np.argmax(ok)
    return rows[index]


def dipole_field(log, moment, azimuth, distance=DIPOLE_DISTANCE):
    """The field of a magnetic dipole fixed in N, in the body frame, scaled so that its
    largest norm over the log is 1: ``b = C(q) (3(m·r̂)r̂ − m)/|r|³`` with ``r = p − p_d``
    (DESIGN §13), ``p`` and ``q`` the log's reference position and attitude (``opt_pos``,
    ``opt_quat``, NaN rows held), ``p_d`` ``distance`` from the centre of the movement's
    positions at ``azimuth`` in the horizontal plane, ``m`` the unit ``moment``."""
    if log.pos is None or log.q_ref is None:
        raise ValueError(f"{log.name}: --perturb dipole needs reference positions and attitudes (opt_pos, opt_quat)")
    pos, q = _filled(log.pos), _filled(log.q_ref)
    moving = log.movement if log.movement is not None and log.movement.any() else np.ones(len(log), bool)
    centre = np.mean(pos[moving], axis=0)
    side = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])  # horizontal in ENU and NED alike
    r = pos - (centre + distance * side)
    dist = np.linalg.norm(r, axis=1, keepdims=True)
    unit = r / dist
    field_n = (3 * (unit @ moment)[:, None] * unit - moment) / dist ** 3
    field_b = np.einsum("nji,nj->ni", _matrices(q / np.linalg.norm(q, axis=1, keepdims=True)), field_n)
    return field_b / np.max(np.linalg.norm(field_b, axis=1))


def _matrices(q):
    """(N, 3, 3) rotation matrices body → N of unit quaternions (N, 4), ``C(q)ᵀ``."""
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)


def attach_profile(log):
    """(N,) from 0 to 1: an attached magnet's presence, put on :data:`ATTACH_MARGIN`
    before the first movement sample and taken off as long after the last, each over
    :data:`ATTACH_RAMP` s (the whole log where nothing is marked as movement)."""
    moving = np.flatnonzero(log.movement) if log.movement is not None and log.movement.any() else [0, len(log) - 1]
    on, off = log.t[moving[0]] - ATTACH_MARGIN, log.t[moving[-1]] + ATTACH_MARGIN
    return np.clip((log.t - on) / ATTACH_RAMP, 0, 1) * np.clip((off + ATTACH_RAMP - log.t) / ATTACH_RAMP, 0, 1)


def magnetometer_mode(log):
    """``9D`` (a magnetometer at every sample), ``9D, magnetometer at P % of the
    samples`` or ``6D (no magnetometer)``."""
    present = log.mag_present
    if present.all():
        return "9D"
    if not present.any():
        return "6D (no magnetometer)"
    return f"9D, magnetometer at {100 * present.mean():.3g} % of the samples"


def _is_number(text):
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False


def broad_trials(directory):
    """The BROAD trial files in ``directory``, sorted."""
    if not os.path.isdir(directory):
        raise ValueError(f"{directory}: no such folder")
    files = sorted(os.path.join(directory, f) for f in os.listdir(directory) if f.endswith(".hdf5"))
    if not files:
        raise ValueError(f"{directory}: no .hdf5 trials")
    return files


def group_of(name):
    """``"undisturbed"`` or ``"disturbed"`` from a BROAD trial's name."""
    return "disturbed" if "_disturbed_" in name else "undisturbed"
