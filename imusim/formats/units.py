"""Units of a recording's quantities: the spellings each quantity accepts, the check that a
declared unit belongs to its quantity, and the ``time=ms,acc=g,gyro=deg/s`` text of the command
line's ``--units`` (docs/conventions.md, "Names and units").

Only the CSV reader takes units: every other format fixes its own (Razor counts, VectorNav and
EuRoC SI, ULog and ROS 2 SI by their message definitions, BROAD SI), so a unit given for one of
those is refused rather than silently ignored.
"""

from __future__ import annotations

import math

from imusim.core.errors import UsageError, UserError

# scale to SI per unit spelling, per quantity
UNITS: dict[str, dict[str, float]] = {
    "time": {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9},
    "acc": {
        "m/s^2": 1.0,
        "m/s2": 1.0,
        "ms^-2": 1.0,
        "m s^-2": 1.0,
        "m_s2": 1.0,
        "mps2": 1.0,
        "g": 9.80665,
        "mg": 9.80665e-3,
    },
    "gyro": {
        "rad/s": 1.0,
        "rad_s": 1.0,
        "rads^-1": 1.0,
        "rad s^-1": 1.0,
        "rps": 1.0,
        "deg/s": math.pi / 180.0,
        "deg_s": math.pi / 180.0,
        "dps": math.pi / 180.0,
    },
    "mag": {"ut": 1.0, "nt": 1e-3, "mt": 1e3, "t": 1e6, "g": 100.0, "gauss": 100.0, "mg": 0.1},
}
SI_UNIT = {"time": "s", "acc": "m/s^2", "gyro": "rad/s", "mag": "uT"}
QUANTITY_NAMES = {"time": "time", "acc": "acceleration", "gyro": "angular rate", "mag": "magnetic field"}

# formats whose units are fixed by the format itself (see the module docstring)
UNITS_FROM_OPTION = ("csv",)


def _key(unit: str) -> str:
    return unit.strip().lower().replace(" ", "")


def _lookup(quantity: str, unit: str) -> float | None:
    key = _key(unit)
    for spelling, scale in UNITS[quantity].items():
        if _key(spelling) == key:
            return scale
    return None


def unit_scale(quantity: str, unit: str | None, *, path=None, column: str | None = None) -> float:
    """The factor that takes ``quantity`` from ``unit`` to SI (1 for None: SI assumed).

    Raises
    ------
    UserError
        A unit of another quantity (``gx [m/s^2]``: an acceleration unit on a gyro column) or an
        unknown one, naming the file, the column (line 1, the header) and the unit.
    """
    if unit is None:
        return 1.0
    scale = _lookup(quantity, unit)
    if scale is not None:
        return scale
    where = f"column '{column}'" if column else f"--units {quantity}"
    known = ", ".join(sorted(UNITS[quantity]))
    # 'g' and 'mg' are accelerations and (gauss, milligauss) magnetic fields: both are named
    others = [QUANTITY_NAMES[q] for q in UNITS if q != quantity and _lookup(q, unit) is not None]
    if others:
        what = (
            f"'{unit}' is a unit of {' or '.join(others)}, not of {QUANTITY_NAMES[quantity]} "
            f"({quantity} units: {known})"
        )
    else:
        what = f"unknown {quantity} unit '{unit}' (known: {known})"
    raise UserError(f"{where}: {what}", path=path, line=1 if column else None)


def parse_units(texts) -> dict[str, str]:
    """``--units`` values -> {quantity: unit}, each unit checked against its quantity.

    Parameters
    ----------
    texts : str or iterable of str
        ``"time=ms,acc=g,gyro=deg/s"``; several texts (a repeated option) are merged, a quantity
        given twice with different units is refused.

    Raises
    ------
    UsageError
        An unknown quantity, a missing ``=``, an empty unit, a unit of another quantity, or a
        quantity given twice.

    Examples
    --------
    >>> parse_units("time=ms, acc=g,gyro=deg/s")
    {'time': 'ms', 'acc': 'g', 'gyro': 'deg/s'}
    """
    if texts is None:
        return {}
    if isinstance(texts, str):
        texts = [texts]
    out: dict[str, str] = {}
    for text in texts:
        for item in str(text).split(","):
            item = item.strip()
            if not item:
                continue
            quantity, sep, unit = item.partition("=")
            quantity, unit = quantity.strip().lower(), unit.strip()
            if not sep or not unit:
                raise UsageError(f"--units: '{item}' is not QUANTITY=UNIT (e.g. time=ms,acc=g,gyro=deg/s)")
            if quantity not in UNITS:
                raise UsageError(f"--units: unknown quantity '{quantity}' (one of {', '.join(UNITS)})")
            try:
                unit_scale(quantity, unit)
            except UserError as exc:
                raise UsageError(exc.reason) from None
            if quantity in out and _key(out[quantity]) != _key(unit):
                raise UsageError(f"--units: {quantity} given twice ({out[quantity]} and {unit})")
            out[quantity] = unit
    return out


def check_units_apply(fmt: str, units: dict | None, path=None) -> None:
    """Refuse units given for a format that fixes its own (:data:`UNITS_FROM_OPTION`)."""
    if units and fmt not in UNITS_FROM_OPTION:
        given = ",".join(f"{k}={v}" for k, v in units.items())
        raise UserError(
            f"--units {given}: the {fmt} format fixes its own units; --units is for a CSV", path=path
        )


__all__ = ["QUANTITY_NAMES", "SI_UNIT", "UNITS", "check_units_apply", "parse_units", "unit_scale"]
