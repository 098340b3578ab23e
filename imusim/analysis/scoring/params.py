"""``key=value`` estimator parameters (the command line's ``-p``) into typed values.

Shared by every command that runs an estimator (estimate, score, sweep, broad): values are parsed
as bool, int, float or str (in that order), names are checked against the estimator's
:class:`~imusim.estimators.registry.Param` list, and mistakes become a :class:`~imusim.core.errors.UserError`
that lists the valid names.
"""

from __future__ import annotations

from collections.abc import Iterable

from imusim.core.errors import UserError, suggest

_TRUE = {"true", "yes", "on"}
_FALSE = {"false", "no", "off"}


def parse_value(text: str) -> bool | int | float | str | list:
    """'true'/'false' (also yes/no/on/off) -> bool, '3' -> int, '1e-3' -> float,
    'a,b,c' -> list of numbers (e.g. a per-axis bias or a [start, end] segment), else str."""
    s = text.strip()
    if "," in s:
        parts = [parse_value(x) for x in s.split(",")]
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in parts):
            return [float(x) for x in parts]
        return s
    low = s.lower()
    if low in _TRUE:
        return True
    if low in _FALSE:
        return False
    try:
        return int(s)
    except ValueError:
        pass
    try:
        return float(s)
    except ValueError:
        return s


def parse_params(items: Iterable[str] | None, spec=None) -> dict:
    """Turn ``["key=value", ...]`` into a dict of typed values.

    Parameters
    ----------
    items : iterable of str or None
        The ``-p`` arguments.
    spec : estimators.registry.EstimatorSpec or None
        When given, names not among its parameters raise :class:`UserError` listing the valid
        ones, and a value whose default is a float accepts an int (``-p beta=1`` means 1.0); a
        value of the wrong kind for a numeric or bool parameter is rejected.

    Returns
    -------
    dict
    """
    out: dict = {}
    params = {} if spec is None else {p.name: p for p in spec.params}
    for item in items or ():
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UserError(f"parameter {item!r} is not KEY=VALUE")
        value = parse_value(raw)
        if spec is not None:
            if key not in params:
                valid = ", ".join(params) or "(none)"
                raise UserError(
                    f"estimator '{spec.name}' has no parameter '{key}'{suggest(key, params)}; valid: {valid}"
                )
            value = _coerce(spec.name, params[key], value, raw)
        if key in out:
            raise UserError(f"parameter '{key}' given twice")
        out[key] = value
    return out


def _coerce(est_name: str, param, value, raw: str):
    default = param.default
    where = f"estimator '{est_name}' parameter '{param.name}'"
    if param.choices is not None and value not in param.choices:
        raise UserError(f"{where} must be one of {', '.join(map(str, param.choices))}, got {raw!r}")
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise UserError(f"{where} is a bool (true/false), got {raw!r}")
        return value
    if isinstance(default, int) and not isinstance(value, bool):
        if isinstance(value, int):
            return value
        raise UserError(f"{where} is an integer, got {raw!r}")
    if isinstance(default, float):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        raise UserError(f"{where} is a number [{param.unit}], got {raw!r}")
    return value
