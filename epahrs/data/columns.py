"""Which column of a CSV log is which, and in what unit.

The canonical columns are ``t``, ``gyr_x..z``, ``acc_x..z``, ``mag_x..z`` and optionally
``qw, qx, qy, qz`` and ``movement``. A header names them in the project's own style
(``gyr_x``) or a vendor's (``Gyroscope X (deg/s)``, x-io's export): a name is matched
after the unit in parentheses or brackets is taken off, case and separators ignored,
against the aliases below; the unit is read from that suffix. ``columns`` (canonical
name → header name) and ``units`` (sensor → unit) cover any other header; an unknown
unit is refused by name.
"""

from __future__ import annotations

import math
import re

#: Aliases of each sensor's name (compared lower-case, without separators).
SENSORS = {
    "gyr": ("gyr", "gyro", "gyroscope", "angularvelocity", "angularrate", "rate"),
    "acc": ("acc", "accel", "accelerometer", "acceleration"),
    "mag": ("mag", "magnetometer", "magneticfield", "compass"),
}
TIME_NAMES = ("t", "time", "timestamp", "times")
REFERENCE = {"qw": ("qw", "quatw", "quaternionw"), "qx": ("qx", "quatx", "quaternionx"),
             "qy": ("qy", "quaty", "quaterniony"), "qz": ("qz", "quatz", "quaternionz")}
REQUIRED = ("t",) + tuple(f"{s}_{a}" for s in SENSORS for a in "xyz")
OPTIONAL = tuple(REFERENCE) + ("movement",)

#: Known units: the factor to the project's (s, rad/s, m/s²; the magnetometer's unit
#: does not matter, only its direction is used).
UNITS = {
    "t": {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9},
    "gyr": {"rad/s": 1.0, "rads": 1.0, "deg/s": math.pi / 180, "dps": math.pi / 180, "°/s": math.pi / 180,
            "degs": math.pi / 180},
    "acc": {"m/s^2": 1.0, "m/s2": 1.0, "m/s²": 1.0, "mps2": 1.0, "g": 9.80665},
    "mag": {"ut": 1.0, "µt": 1.0, "nt": 1.0, "mt": 1.0, "t": 1.0, "gauss": 1.0, "g": 1.0, "mg": 1.0,
            "mgauss": 1.0, "a.u.": 1.0, "au": 1.0, "1": 1.0},
}
_SUFFIX = re.compile(r"^(.*?)\s*[\(\[]\s*([^\)\]]*?)\s*[\)\]]\s*$")


def split_unit(header):
    """``("Gyroscope X", "deg/s")`` of ``"Gyroscope X (deg/s)"``; ``(name, None)``
    without a unit suffix."""
    m = _SUFFIX.match(header.strip())
    return (m.group(1).strip(), m.group(2)) if m else (header.strip(), None)


def _key(name):
    return re.sub(r"[^a-z0-9]", "", name.lower())


def canonical(name):
    """The canonical column a header name (its unit taken off) stands for, or ``None``."""
    key = _key(name)
    if key in TIME_NAMES:
        return "t"
    if key == "movement":
        return "movement"
    for ref, aliases in REFERENCE.items():
        if key in aliases:
            return ref
    if key[-1:] in ("x", "y", "z"):
        stem = key[:-1]
        for sensor, aliases in SENSORS.items():
            if stem in aliases:
                return f"{sensor}_{key[-1]}"
    return None


def parse_mapping(text, what):
    """``"a=b,c=d"`` as ``{"a": "b", "c": "d"}`` (``--columns``, ``--units``)."""
    out = {}
    for item in filter(None, (p.strip() for p in (text or "").split(","))):
        if "=" not in item:
            raise ValueError(f"{what}: expected NAME=VALUE, got {item!r}")
        k, v = (s.strip() for s in item.split("=", 1))
        out[k] = v
    return out


def resolve(header, columns=None, units=None, fname="log"):
    """``({canonical: index}, {sensor: factor})`` for a header row. ``columns`` maps
    canonical names to header names, ``units`` sensors (``t``, ``gyr``, ``acc``, ``mag``)
    to units; both override what the header says. ``ValueError`` names what is missing,
    ambiguous or unknown."""
    columns, units = dict(columns or {}), dict(units or {})
    for name in columns:
        if name not in REQUIRED + OPTIONAL:
            raise ValueError(f"--columns: unknown column {name!r}; known: {', '.join(REQUIRED + OPTIONAL)}")
    for sensor in units:
        if sensor not in UNITS:
            raise ValueError(f"--units: unknown sensor {sensor!r}; known: {', '.join(UNITS)}")
    index, found_units = {}, {}
    stripped = [split_unit(h) for h in header]
    for canon, wanted in columns.items():
        hits = [i for i, h in enumerate(header) if h.strip() == wanted or stripped[i][0] == wanted]
        if not hits:
            raise ValueError(f"{fname}: --columns names {wanted!r} for {canon}, not in the header "
                             f"({','.join(header)})")
        index[canon] = hits[0]
    for i, (name, unit) in enumerate(stripped):
        canon = canonical(name)
        if canon is None or canon in columns:
            continue
        if canon in index:
            raise ValueError(f"{fname}: columns {header[index[canon]]!r} and {header[i]!r} are both {canon}; "
                             f"choose one with --columns {canon}=NAME")
        index[canon] = i
    for canon, i in index.items():
        unit = stripped[i][1]
        sensor = canon.split("_")[0]
        if unit is None or sensor not in UNITS or sensor in units:  # --units overrides the header
            continue
        if sensor in found_units and found_units[sensor][0] != unit:
            raise ValueError(f"{fname}: {found_units[sensor][1]!r} and {header[i]!r} give {sensor} in different "
                             "units; give one with --units")
        found_units.setdefault(sensor, (unit, header[i]))
    mag = [f"mag_{a}" for a in "xyz"]
    missing = [c for c in REQUIRED if c not in index and not (c in mag and not any(m in index for m in mag))]
    if missing:
        raise ValueError(f"{fname}: missing column(s) {', '.join(missing)} (header: {','.join(header)}); "
                         "name them with --columns, e.g. --columns gyr_x=GX")
    factors = {}
    for sensor in UNITS:
        unit, where = (units[sensor], "--units") if sensor in units else found_units.get(sensor, (None, None))
        factors[sensor] = unit_factor(sensor, unit, fname, where)
    return index, factors


def unit_factor(sensor, unit, fname, where=None):
    """The factor from ``unit`` to the project's unit of ``sensor`` (1 for none);
    ``ValueError`` naming an unknown one (and ``where`` it was given)."""
    if unit is None:
        return 1.0
    table = UNITS[sensor]
    key = unit.strip().lower().replace(" ", "")
    if key not in table:
        raise ValueError(f"{fname}: unknown unit {unit!r} for {sensor}{f' ({where})' if where else ''}; "
                         f"known: {', '.join(table)}")
    return table[key]
