"""Fast fixed-point CSV formatting of float tables (compiled), for the truth files.

Python's ``'%.9f' % x`` costs about a microsecond per value, which made the truth file the most
expensive part of the generation pipeline. Here every value is written with a fixed number of
decimals per column by integer arithmetic in a numba loop: ``round(x * 10**d)`` split into
integer and fractional digits. The printed value is within half a unit (plus the rounding of the product) of the last decimal of
``x`` (it may differ from Python's correctly rounded output in the last digit on exact ties, never
by more). NaN is written ``nan`` and infinities ``inf``/``-inf``.
"""

from __future__ import annotations

import numba
import numpy as np

_MAX_SCALED = 9.0e18  # int64 limit for round(x * 10**d)


@numba.njit(cache=True, nogil=True)
def _format(table, decimals, out):
    n, m = table.shape
    pos = 0
    digits = np.empty(24, dtype=np.uint8)
    for i in range(n):
        for j in range(m):
            if j > 0:
                out[pos] = 44  # ','
                pos += 1
            x = table[i, j]
            d = decimals[j]
            if x != x:
                out[pos] = 110
                out[pos + 1] = 97
                out[pos + 2] = 110
                pos += 3
                continue
            if x == np.inf or x == -np.inf:
                if x < 0:
                    out[pos] = 45
                    pos += 1
                out[pos] = 105
                out[pos + 1] = 110
                out[pos + 2] = 102
                pos += 3
                continue
            scaled = np.rint(x * 10.0**d)
            neg = scaled < 0
            v = np.int64(-scaled if neg else scaled)
            if neg:
                out[pos] = 45  # '-'
                pos += 1
            nd = 0
            while v > 0 or nd <= d:
                digits[nd] = 48 + v % 10
                v //= 10
                nd += 1
            for k in range(nd - 1, -1, -1):
                out[pos] = digits[k]
                pos += 1
                if k == d and d > 0:
                    out[pos] = 46  # '.'
                    pos += 1
        out[pos] = 10  # '\n'
        pos += 1
    return pos


def format_fixed(table: np.ndarray, decimals) -> bytes:
    """Format ``table`` (N, M) as CSV lines with ``decimals[j]`` digits after the point in column j.

    Parameters
    ----------
    table : (N, M) float64
    decimals : (M,) int
        Digits after the decimal point per column (0 to 12).

    Returns
    -------
    bytes
        ``N`` lines, comma separated, each ending in ``\\n``.
    """
    table = np.ascontiguousarray(table, dtype=np.float64)
    dec = np.asarray(decimals, dtype=np.int64)
    if table.ndim != 2 or dec.shape != (table.shape[1],):
        raise ValueError(f"table must be (N, M) with M decimals, got {table.shape} and {dec.shape}")
    if np.any(dec < 0) or np.any(dec > 12):
        raise ValueError("decimals must be between 0 and 12")
    if len(table) == 0:
        return b""
    finite = np.where(np.isfinite(table), np.abs(table), 0.0)
    if np.any(finite * 10.0 ** dec[None, :] >= _MAX_SCALED):
        fmt = ",".join(f"%.{d}f" for d in dec.tolist()) + "\n"
        return "".join([fmt % tuple(r) for r in table.tolist()]).encode("ascii")
    # widest value: sign + 19 digits + point + decimals + separator
    out = np.empty(table.shape[0] * (int(np.sum(dec)) + 23 * table.shape[1]) + 1, dtype=np.uint8)
    used = _format(table, dec, out)
    return out[:used].tobytes()
