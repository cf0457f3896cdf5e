"""Disturbances added to a recorded log's magnetometer (``--perturb``): the
magnetometer taken away or slowed, a hard-iron offset, a dipole fixed in the room on
the trial's own path, a magnet attached to the sensor (DESIGN §13). Each case is made
from the log's own motion and its own median field norm.
"""

from __future__ import annotations

import dataclasses
import math
import zlib

import numpy as np

from .simulator import dcms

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
    field_b = np.einsum("nij,nj->ni", dcms(q / np.linalg.norm(q, axis=1, keepdims=True)), field_n)
    return field_b / np.max(np.linalg.norm(field_b, axis=1))


def attach_profile(log):
    """(N,) from 0 to 1: an attached magnet's presence, put on :data:`ATTACH_MARGIN`
    before the first movement sample and taken off as long after the last, each over
    :data:`ATTACH_RAMP` s (the whole log where nothing is marked as movement)."""
    moving = np.flatnonzero(log.movement) if log.movement is not None and log.movement.any() else [0, len(log) - 1]
    on, off = log.t[moving[0]] - ATTACH_MARGIN, log.t[moving[-1]] + ATTACH_MARGIN
    return np.clip((log.t - on) / ATTACH_RAMP, 0, 1) * np.clip((off + ATTACH_RAMP - log.t) / ATTACH_RAMP, 0, 1)


def _is_number(text):
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False
