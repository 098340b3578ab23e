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


def _entry(spec, source: str) -> dict:
    """One estimator's dict; ``source`` only for one that is not built in (the built-ins' JSON
    stays what it was before plugins existed)."""
    entry = {
        "name": spec.name,
        "summary": spec.summary,
        "outputs": list(spec.outputs),
        "inputs": list(spec.inputs),
        "params": [
            {
                "name": p.name,
                "default": p.default,
                "unit": p.unit,
                "description": p.description,
                "choices": None if p.choices is None else list(p.choices),
            }
            for p in spec.params
        ],
    }
    if source != "built-in":
        entry["source"] = source
    return entry


def describe(name: str | None = None) -> tuple[list[dict], list[str]]:
    """(plain dicts of one or every estimator: built-ins sorted by name, then plugins sorted by
    name; messages about plugins that could not be listed)."""
    from imusim.estimators.registry import REGISTRY
    from imusim.analysis.scoring import plugins
    from imusim.analysis.scoring.evaluate import get_spec

    if name:
        spec = get_spec(name)
        source = (
            "built-in"
            if REGISTRY.get(name) is spec
            else ("module" if plugins.is_reference(name) else "plugin")
        )
        return [_entry(spec, source)], []
    items = [_entry(REGISTRY[k], "built-in") for k in sorted(REGISTRY)]
    loaded, problems = plugins.plugin_specs()
    items += [_entry(spec, f"plugin ({plugin.distribution}: {plugin.value})") for plugin, spec in loaded]
    return items, problems


def format_text(items: list[dict]) -> str:
    lines = []
    for e in items:
        nine = "  (9-axis: needs the magnetometer)" if "mag" in e.get("inputs", ()) else ""
        origin = "" if e.get("source", "built-in") == "built-in" else f"  {e['source']}"
        lines.append(f"{e['name']}  [{', '.join(e['outputs'])}]{nine}{origin}")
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
    items, problems = describe(args.name)
    if args.json:
        print(json.dumps(items if args.name is None else items[0], indent=2, default=str))
    else:
        print(format_text(items), end="")
    for msg in problems:
        print(f"imu-testbench estimators: {msg}", file=sys.stderr)
    return 0
