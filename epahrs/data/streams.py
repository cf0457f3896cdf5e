"""Logs with one stream per sensor, each on its own stamps: a folder of one CSV file per
sensor (``Gyroscope.csv``, ``Accelerometer.csv``, ``Magnetometer.csv``: a time column
and x, y, z), or one CSV whose rows each carry one sensor (``t,sensor,x,y,z``), merged
onto the gyro's clock (docs/logs.md, "One stream per sensor")."""

from __future__ import annotations

import csv
import os

import numpy as np

from .columns import SENSORS, _key, canonical, split_unit, unit_factor
from .log import Log, check_log

#: The sensor a file or a row's ``sensor`` field is, by its name's aliases.
NAMES = {alias: sensor for sensor, aliases in SENSORS.items() for alias in aliases}


def sensor_of(name):
    """``gyr``, ``acc`` or ``mag`` for a file's or a row's sensor name, else ``None``."""
    key = _key(os.path.splitext(os.path.basename(name))[0])
    return NAMES.get(key) or next((s for alias, s in NAMES.items() if len(alias) > 3 and alias in key), None)


def _unit_factor(sensor, unit, units, fname):
    """``columns.unit_factor`` of ``units[sensor]`` (``--units``), else of ``unit``."""
    return unit_factor(sensor, units[sensor], fname, "--units") if sensor in units else \
        unit_factor(sensor, unit, fname)


def read_sensor_csv(path, sensor, units=None):
    """``(t (n,), v (n, 3))`` of one sensor's CSV file: a time column (``t``, ``time``,
    ``timestamp``) and the x, y, z columns (``x``, ``gyr_x``, ``Gyroscope X (deg/s)``),
    in s and the sensor's unit (rad/s, m/s²; a unit from the names or ``units``)."""
    fname = os.path.basename(path)
    units = dict(units or {})
    with open(path, newline="", encoding="utf-8") as fh:
        try:
            header = [h.strip() for h in next(csv.reader(fh))]
        except StopIteration:
            raise ValueError(f"{fname}: empty file") from None
        try:
            data = np.loadtxt(fh, delimiter=",", ndmin=2, dtype=float)
        except ValueError as exc:
            raise ValueError(f"{fname}: a row that is not {len(header)} numbers ({exc})") from None
    time_at, axes, found = None, {}, {}
    for i, h in enumerate(header):
        name, unit = split_unit(h)
        key = _key(name)
        if canonical(name) == "t" and time_at is None:
            time_at, found["t"] = i, unit
        elif key in ("x", "y", "z") or canonical(name) == f"{sensor}_{key[-1:]}":
            axes[key[-1]] = i
            found.setdefault(sensor, unit)
    if time_at is None or len(axes) != 3:
        raise ValueError(f"{fname}: needs a time column and x, y, z columns (header: {','.join(header)})")
    if data.size == 0:
        raise ValueError(f"{fname}: no rows")
    if data.shape[1] != len(header):
        raise ValueError(f"{fname}: the rows have {data.shape[1]} fields, the header {len(header)}")
    t = data[:, time_at] * _unit_factor("t", found["t"], units, fname)
    v = data[:, [axes[a] for a in "xyz"]] * _unit_factor(sensor, found[sensor], units, fname)
    return t, v


def read_sensor_rows(path, units=None):
    """``{sensor: (t, v)}`` of a CSV whose rows each carry one sensor: a header naming a
    time column, a ``sensor`` column and x, y, z (``t,sensor,x,y,z``), each row's sensor
    by its name (``gyr``, ``Accelerometer``, ...); units from ``units`` (s, rad/s and m/s²
    otherwise)."""
    fname = os.path.basename(path)
    units = dict(units or {})
    rows = {}
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = [_key(split_unit(h)[0]) for h in next(reader, [])]
        try:
            at = [header.index(next(k for k in header if canonical(k) == "t")), header.index("sensor"),
                  header.index("x"), header.index("y"), header.index("z")]
        except (StopIteration, ValueError):
            raise ValueError(f"{fname}: needs the columns t, sensor, x, y, z (header: {','.join(header)})") from None
        for number, row in enumerate(reader, start=2):
            if not row:
                continue
            if len(row) != len(header):
                raise ValueError(f"{fname}: line {number} has {len(row)} fields, the header {len(header)}")
            sensor = sensor_of(row[at[1]])
            if sensor is None:
                raise ValueError(f"{fname}: line {number}: unknown sensor {row[at[1]]!r} (gyr, acc or mag)")
            try:
                rows.setdefault(sensor, []).append([float(row[i]) for i in (at[0], at[2], at[3], at[4])])
            except ValueError:
                raise ValueError(f"{fname}: line {number} has a field that is not a number") from None
    out = {}
    for sensor, values in rows.items():
        arr = np.array(values)
        out[sensor] = (arr[:, 0] * _unit_factor("t", None, units, fname),
                       arr[:, 1:] * _unit_factor(sensor, None, units, fname))
    return out


def read_sensor_folder(path, units=None):
    """``{sensor: (t, v)}`` of a folder of one CSV file per sensor, each by its name."""
    found = {}
    for name in sorted(os.listdir(path)):
        sensor = sensor_of(name) if name.lower().endswith(".csv") else None
        if sensor is None:
            continue
        if sensor in found:
            raise ValueError(f"{path}: two {sensor} files, {found[sensor][0]} and {name}")
        found[sensor] = (name, read_sensor_csv(os.path.join(path, name), sensor, units))
    return {sensor: value for sensor, (_, value) in found.items()}


def to_gyro_clock(t, gyr, t_reading, v):
    """The readings ``v`` at their stamps ``t_reading`` on the gyro's samples ``t``: each
    on the first sample at or after its stamp, turned by the gyro from its stamp to the
    middle of that sample's interval, where a reading averaged over the interval belongs
    (the default ``reading_lag`` of half an interval: ``toolkit.at_sample``'s first-order
    turn, ``v − (ω lag)×v``, with ``lag`` the time from the stamp to the middle); two
    readings on one sample, their mean; a sample without a reading, three NaN."""
    out = np.full((len(t), 3), np.nan)
    k = np.searchsorted(t, t_reading, side="left")
    interval = np.diff(t, prepend=t[0] - (t[1] - t[0]))
    keep = (k < len(t)) & (t_reading >= t[0] - interval[0])
    k, t_reading, v = k[keep], t_reading[keep], v[keep]
    lag = (t[k] - interval[k] / 2 - t_reading)[:, None]
    turned = v - np.cross(lag * gyr[k], v)
    sums, counts = np.zeros((len(t), 3)), np.zeros(len(t))
    np.add.at(sums, k, turned)
    np.add.at(counts, k, 1)
    has = counts > 0
    out[has] = sums[has] / counts[has, None]
    return out


def merge_streams(name, streams, frame="ENU", strict_time=False):
    """One :class:`~.log.Log` of ``{sensor: (t, v)}`` on the gyro's clock: its samples the
    gyro's readings (sorted by stamp), the accelerometer's and magnetometer's readings
    placed on them by :func:`to_gyro_clock` (a sample without an accelerometer reading
    is bridged by the gyro in a run; without a magnetometer one, it has none)."""
    if "gyr" not in streams or "acc" not in streams:
        raise ValueError(f"{name}: needs a gyro and an accelerometer stream, has {sorted(streams)}")
    order = {s: np.argsort(t, kind="stable") for s, (t, _) in streams.items()}
    streams = {s: (t[order[s]], v[order[s]]) for s, (t, v) in streams.items()}
    t, gyr = streams["gyr"]
    if len(t) < 2:
        raise ValueError(f"{name}: {len(t)} gyro readings; needs 2 at least")
    keep = np.r_[True, np.diff(t) > 0]  # the gyro's repeated stamps: its first reading
    t, gyr = t[keep], gyr[keep]
    acc = to_gyro_clock(t, gyr, *streams["acc"])
    mag = to_gyro_clock(t, gyr, *streams["mag"]) if "mag" in streams else np.full((len(t), 3), np.nan)
    return check_log(Log(name, t, gyr, acc, mag, frame=frame), strict_time)
