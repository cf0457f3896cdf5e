"""One recorded IMU log, as every reader returns it, and the checks every reader makes."""

from __future__ import annotations

import dataclasses

import numpy as np

#: A log with more of its rows going back than this fraction (and more than one) is
#: refused: its clock, or the column read as time, is wrong (a few rows re-sent late
#: are skipped).
MAX_BACK_FRACTION = 0.01
#: An interval longer than this many median intervals is a gap: bridged by the gyro as
#: any other interval, and counted in :class:`TimeReport`.
GAP_INTERVALS = 5
GYRO_MAX_RAD_S = 35.0  #: 2000 °/s: larger readings are a gyro in °/s
ACC_REST_RANGE = (5.0, 15.0)  #: m/s², plausible median |acc|; near 1 is an accelerometer in g


@dataclasses.dataclass
class Log:
    """One recording, one row per sample."""

    name: str
    t: np.ndarray
    gyr: np.ndarray
    acc: np.ndarray
    mag: np.ndarray
    q_ref: np.ndarray | None = None  #: (N, 4) reference, body → N (NaN where missing)
    movement: np.ndarray | None = None  #: (N,) bool, samples to score
    frame: str = "ENU"
    pos: np.ndarray | None = None  #: (N, 3) reference position in N, m (NaN where missing)
    time_report: TimeReport | None = None  #: what :func:`tidy_time` did to the stamps as read

    @property
    def rate(self):
        return 1.0 / float(np.median(np.diff(self.t)))

    def __len__(self):
        return len(self.t)

    @property
    def mag_present(self):
        """(N,) bool: the samples with a magnetometer reading (a row of three NaN has none)."""
        return ~np.all(np.isnan(self.mag), axis=1)


@dataclasses.dataclass(frozen=True)
class TimeReport:
    """What :func:`tidy_time` did: rows fused into the sample of a repeated stamp (their
    readings differed), rows dropped as copies of the row before, rows dropped as their
    stamp went back, and the gaps (:data:`GAP_INTERVALS`)."""

    fused: int = 0
    identical: int = 0
    back: int = 0
    gaps: int = 0
    longest_gap: float = 0.0  #: s, the longest interval
    gap_threshold: float = 0.0  #: s

    def __str__(self):
        return (f"{self.fused} repeated stamps fused, {self.identical} identical rows dropped, {self.back} going "
                f"back, {self.gaps} gaps over {1e3 * self.gap_threshold:.3g} ms, the longest interval "
                f"{self.longest_gap:.3g} s")


def tidy_time(log):
    """``log`` on stamps that increase (docs/logs.md, "Time stamps"):
    a row whose stamp is before one already read is dropped (``back``); rows with the same
    stamp become one sample, dropped when they repeat the row before exactly
    (``identical``), else fused into the mean of their readings (a magnetometer reading's
    mean over the rows that have one; the references of the last row); the gaps are
    counted. Returns the log with its :class:`TimeReport`; a log whose stamps are not
    finite is returned as it is, for :func:`check_log` to refuse; ``ValueError`` when more
    than :data:`MAX_BACK_FRACTION` of the rows go back."""
    t = np.asarray(log.t, dtype=float)
    if len(t) < 2 or not np.all(np.isfinite(t)):
        return log
    back = t < np.maximum.accumulate(t)
    if back.sum() > max(1, MAX_BACK_FRACTION * len(t)):
        raise ValueError(f"{log.name}: time is not increasing: {int(back.sum())} of {len(t)} rows go back (the "
                         f"first at row {int(np.argmax(back))}), more than {MAX_BACK_FRACTION:.0%}; is the time "
                         "column the time, and the rows in the order recorded?")
    rows = {name: getattr(log, name) for name in ("gyr", "acc", "mag", "q_ref", "movement", "pos")}
    if back.any():  # copies: a clean log's arrays are kept as they are
        rows = {name: (None if v is None else np.asarray(v)[~back]) for name, v in rows.items()}
        t = t[~back]
    starts = np.flatnonzero(np.r_[True, np.diff(t) > 0])
    fused = identical = 0
    if len(starts) < len(t):
        rows = {name: (None if v is None else np.array(v)) for name, v in rows.items()}
        sizes = np.diff(np.r_[starts, len(t)])
        for start, size in zip(starts[sizes > 1], sizes[sizes > 1]):
            block = slice(start, start + size)
            same = all(v is None or all(np.array_equal(v[start], v[k], equal_nan=True) for k in
                                       range(start + 1, start + size)) for v in rows.values())
            if same:
                identical += size - 1
                continue
            fused += size - 1
            for name in ("gyr", "acc"):
                rows[name][start] = rows[name][block].mean(axis=0)
            mag = rows["mag"][block]
            present = ~np.all(np.isnan(mag), axis=1)
            if present.any():
                rows["mag"][start] = mag[present].mean(axis=0)
            for name in ("q_ref", "movement", "pos"):
                if rows[name] is not None:
                    rows[name][start] = rows[name][start + size - 1]
        rows = {name: (None if v is None else v[starts]) for name, v in rows.items()}
        t = t[starts]
    dt = np.diff(t)
    threshold = GAP_INTERVALS * float(np.median(dt)) if len(dt) else 0.0
    after = np.flatnonzero(dt > threshold) + 1
    if len(after):  # the rate over a gap: the trapezoid of the readings at its two ends
        gyr = np.array(rows["gyr"], dtype=float)
        ends = gyr[after - 1] + gyr[after]
        bridged = np.all(np.isfinite(ends), axis=1)
        gyr[after[bridged]] = 0.5 * ends[bridged]
        rows["gyr"] = gyr
    report = TimeReport(fused, identical, int(back.sum()), len(after), float(dt.max()) if len(dt) else 0.0,
                        threshold)
    return dataclasses.replace(log, t=t, time_report=report, **rows)


def check_log(log, strict_time=False):
    """Raise ``ValueError`` for a log no estimator should be given. Its stamps are first
    tidied (:func:`tidy_time`) unless ``strict_time``: then a repeated stamp or one that
    goes back refuses the log."""
    if not strict_time:
        log = tidy_time(log)
    n = len(log.t)
    where = f"{log.name}: "
    if n < 2:
        raise ValueError(f"{where}needs at least 2 samples, has {n}")
    for name in ("gyr", "acc", "mag"):
        arr = getattr(log, name)
        if arr.shape != (n, 3):
            raise ValueError(f"{where}{name} has shape {arr.shape}, expected ({n}, 3)")
        if np.all(np.isnan(arr)):
            if name == "mag":  # no magnetometer: the estimators run without one
                continue
            raise ValueError(f"{where}the {name} channel is all NaN")
        bad = np.all(np.isnan(arr), axis=0)
        if np.any(bad):
            raise ValueError(f"{where}{name} axis {'xyz'[int(np.argmax(bad))]} is all NaN")
    for name, width in (("q_ref", 4), ("pos", 3)):
        arr = getattr(log, name)
        if arr is not None and arr.shape != (n, width):
            raise ValueError(f"{where}the reference {name} has shape {arr.shape}, expected ({n}, {width})")
    if log.movement is not None and np.shape(log.movement) != (n,):
        raise ValueError(f"{where}the movement mask has shape {np.shape(log.movement)}, expected ({n},)")
    if not np.all(np.isfinite(log.t)):
        raise ValueError(f"{where}time has non-finite values (first at row {int(np.argmax(~np.isfinite(log.t)))})")
    dt = np.diff(log.t)
    if np.any(dt == 0):
        raise ValueError(f"{where}duplicated time at row {int(np.argmax(dt == 0)) + 1}")
    if np.any(dt < 0):
        raise ValueError(f"{where}time is not increasing (goes back at row {int(np.argmax(dt < 0)) + 1})")
    gmax = float(np.nanmax(np.abs(log.gyr)))
    if gmax > GYRO_MAX_RAD_S:
        raise ValueError(f"{where}gyro reaches {gmax:.1f}, more than {GYRO_MAX_RAD_S:g} rad/s (2000 °/s): "
                         "it looks like °/s; convert to rad/s")
    acc_norm = float(np.nanmedian(np.linalg.norm(log.acc, axis=1)))
    if not ACC_REST_RANGE[0] <= acc_norm <= ACC_REST_RANGE[1]:
        hint = "it looks like g; multiply by 9.81" if 0.5 <= acc_norm <= 1.5 else "expected about 9.81 m/s²"
        raise ValueError(f"{where}median |acc| is {acc_norm:.3g}: {hint}")
    return log
