"""``imu-testbench estimators``: every estimator, built in or installed as a plugin, with its
parameters, units and defaults.

Plugins are the entry points of the group ``imu_testbench.estimators``
(:mod:`imusim.analysis.scoring.plugins`, docs/plugins.md); one that cannot be loaded, or whose name a
built-in already has, is reported on standard error and left out of the list. ``NAME`` may be any
name ``-e`` takes, ``module:function`` included.
"""

from __future__ import annotations

import json
import sys

NAME = "estimators"
HELP = "list the attitude estimators (built-in and plugins) with their parameters, units and defaults"


def add_arguments(p) -> None:
    p.add_argument(
        "name", nargs="?", default=None, help="show only this estimator (a name, or MODULE:FUNCTION)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")


def format_text(items: list[dict]) -> str:
    lines = []
    for e in items:
        nine = "  (9-axis: needs the magnetometer)" if "mag" in e.get("inputs", ()) else ""
        origin = "" if e.get("source", "built-in") == "built-in" else f"  {e['source']}"
        offline = "  (acausal: offline, each sample uses later ones)" if e.get("acausal") else ""
        lines.append(f"{e['name']}  [{', '.join(e['outputs'])}]{nine}{offline}{origin}")
        lines.append(f"    {e['summary']}")
        if not e["params"]:
            lines.append("    (no parameters)")
        w = max([len(p["name"]) for p in e["params"]] + [4])
        for p in e["params"]:
            unit = "" if p["unit"] in ("-", "") else f" [{p['unit']}]"
            choices = f" (one of: {', '.join(map(str, p['choices']))})" if p["choices"] else ""
            lines.append(f"    -p {p['name']:<{w}} = {p['default']!s:<10}{unit}  {p['description']}{choices}")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def run(args) -> int:
    from imusim.analysis.scoring.plugins import describe_estimators

    items, problems = describe_estimators(args.name)
    if args.json:
        print(json.dumps(items if args.name is None else items[0], indent=2, default=str))
    else:
        print(format_text(items), end="")
    for msg in problems:
        print(f"imu-testbench estimators: {msg}", file=sys.stderr)
    return 0
