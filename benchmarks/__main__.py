"""``python -m benchmarks [--quick] [--json OUT.json] [--area AREA ...] [--only TEXT ...]``: run,
print, write JSON.

The only module of the suite that prints. Exit code 0 when every benchmark ran (a target may be
missed, a module may be 'not available yet'), 1 when a benchmark raised (an 'error' row).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import sys
import time

from benchmarks import AREAS
from benchmarks.core import ERROR, REGISTERED, Row, load_average_1min, run_one

_PREFIXES = ((1e9, "G"), (1e6, "M"), (1e3, "k"))


def fmt_number(x: float | None, unit: str = "") -> str:
    """Compact engineering form: 2.41 M lines/s, 3.20 s, 212 MB."""
    if x is None:
        return "-"
    if unit.endswith("/s"):
        for scale, p in _PREFIXES:
            if abs(x) >= scale:
                return f"{x / scale:.3g} {p} {unit}"
        return f"{x:.3g} {unit}"
    return f"{x:.3g} {unit}".rstrip()


def fmt_ratio(r: Row) -> str:
    if r.ratio is None:
        return "-"
    if r.ratio_meaning.startswith("fraction"):
        return f"{r.ratio:.0%}"
    return f"{r.ratio:.3g}x"


def verdict(r: Row) -> str:
    if r.status != "measured" and r.met is None:
        return r.status
    if r.met is None:
        return "info" if not r.target else "not measured"
    return "met" if r.met else "MISSED"


def format_table(rows: list[Row]) -> str:
    """The report table, one line per row, then the notes (limits of missed targets first)."""
    head = ("area", "what", "project", "peer / ceiling", "peer", "ratio", "target", "result")
    lines = []
    for r in rows:
        what = r.what + (" [quick]" if r.quick and r.area == "memory" else "")
        lines.append(
            (
                r.area,
                what,
                fmt_number(r.value, r.unit),
                r.peer or "-",
                fmt_number(r.peer_value, r.unit),
                fmt_ratio(r),
                r.target or "-",
                verdict(r),
            )
        )
    widths = [max(len(h), *(len(x[i]) for x in lines)) if lines else len(h) for i, h in enumerate(head)]
    sep = "  "
    out = [sep.join(h.ljust(w) for h, w in zip(head, widths)), sep.join("-" * w for w in widths)]
    out += [sep.join(c.ljust(w) for c, w in zip(line, widths)).rstrip() for line in lines]
    missed = [r for r in rows if r.met is False]
    if missed:
        out += ["", "limited by:"]
        out += [f"  {r.area} / {r.what}: {r.limited_by or '(no diagnosis)'}" for r in missed]
    noted = [r for r in rows if r.note]
    if noted:
        out += ["", "notes:"]
        out += [f"  {r.area} / {r.what}: {r.note}" for r in noted]
    return "\n".join(out)


def _environment() -> dict:
    env = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
    }
    for mod in ("numpy", "numba", "mujoco", "scipy", "ahrs", "filterpy", "vqf"):
        try:
            m = importlib.import_module(mod)
            env[mod] = getattr(m, "__version__", "installed")
        except ImportError:
            env[mod] = None
    env["OPENBLAS_CORETYPE"] = os.environ.get("OPENBLAS_CORETYPE")
    return env


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks", description="imu-testbench performance benchmark (issue 7 targets)"
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="small sizes, about a minute (memory rows shrunk and marked quick)",
    )
    p.add_argument("--json", metavar="OUT.json", help="also write every row as JSON here")
    p.add_argument(
        "--area", action="append", choices=AREAS, help="run only this area (repeatable; default: all)"
    )
    p.add_argument(
        "--only",
        action="append",
        metavar="TEXT",
        help="run only the benchmarks whose title contains TEXT, case ignored "
        "(repeatable), e.g. --only 'monte carlo 16'",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    areas = args.area or list(AREAS)
    for a in areas:
        importlib.import_module(f"benchmarks.{a}")
    start = time.perf_counter()
    rows: list[Row] = []
    loads: list[float] = []
    only = [t.lower() for t in args.only or []]
    for bench in REGISTERED:
        if bench.area not in areas or only and not any(t in bench.title.lower() for t in only):
            continue
        print(f"... {bench.area}: {bench.title}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        load0 = load_average_1min()
        new = run_one(bench, args.quick)
        for r in new:
            r.details.setdefault("benchmark_wall_s", time.perf_counter() - t0)
            r.details.setdefault("load_average_1min", [load0, load_average_1min()])
        loads += [load0, load_average_1min()]
        rows += new
    if only and not rows:
        print(
            f"no benchmark of {', '.join(areas)} has a title containing "
            f"{' or '.join(repr(t) for t in args.only)}",
            file=sys.stderr,
        )
        return 2
    wall = time.perf_counter() - start
    print(format_table(rows))
    print(
        f"\n{'quick' if args.quick else 'full'} run: {wall:.0f} s wall, "
        f"{sum(r.met is True for r in rows)} met, {sum(r.met is False for r in rows)} missed, "
        f"{sum(r.status == 'not available yet' for r in rows)} not available yet, "
        f"{sum(r.status == ERROR for r in rows)} errors; 1-min load average "
        f"{min(loads, default=0):.1f}-{max(loads, default=0):.1f} on {os.cpu_count()} cores"
    )
    if args.json:
        doc = {
            "quick": args.quick,
            "wall_s": wall,
            "environment": _environment(),
            "load_average_1min": [min(loads, default=0), max(loads, default=0)],
            "rows": [r.as_dict() for r in rows],
        }
        with open(args.json, "w") as fh:
            json.dump(doc, fh, indent=2)
    return 1 if any(r.status == ERROR for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
