"""Byte-for-byte snapshot of the testbench's outputs, for checking that a refactoring changes nothing.

Run it before and after a change and compare the two manifests::

    python tests/snapshot_outputs.py before.json
    ... change the code ...
    python tests/snapshot_outputs.py after.json
    diff before.json after.json        # no output: behaviour unchanged

What it covers: every shipped scenario generated with the razor profile and seed 1 (the ``.txt``,
the ``.truth.csv`` and the ``.json`` less its version and path fields), ``lab``'s ``metrics.json``
and ``score --json`` for every registered estimator on the pitch55 dataset. Only the command line
is used, so the script runs unchanged on any internal layout. It is a script, not a test: the
manifest depends on the installed numpy, scipy and mujoco builds.
"""

from __future__ import annotations

import hashlib
import io
import json
import sys
import tempfile
from contextlib import redirect_stdout
from pathlib import Path

# Fields that name the machine, the checkout (and where it found the data), the code version or the
# wall clock, not the data.
_VOLATILE_KEYS = {"versions", "created", "command", "runtime_s", "real_dir"}


def _cli(*argv) -> str:
    from imusim.cli import main

    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main([str(a) for a in argv])
    if rc != 0:
        raise SystemExit(f"imu-testbench {' '.join(map(str, argv))} exited {rc}")
    return buf.getvalue()


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _doc_sha(doc, work: Path) -> str:
    """sha256 of a JSON document less its volatile fields, with the scratch folder's path neutral."""
    text = json.dumps(_strip(doc), sort_keys=True).replace(str(work), "<work>")
    return _sha(text.encode())


def _strip(doc):
    if isinstance(doc, dict):
        return {k: _strip(v) for k, v in doc.items() if k not in _VOLATILE_KEYS and not k.endswith("path")}
    if isinstance(doc, list):
        return [_strip(v) for v in doc]
    return doc


def snapshot(work: Path) -> dict:
    manifest: dict[str, str] = {}
    # The shipped scenarios, found beside the package: data/scenarios in a checkout.
    scen_dir = Path(__file__).resolve().parent.parent / "data" / "scenarios"
    names = sorted(p.stem for p in scen_dir.glob("*.toml"))
    gen = work / "gen"
    for name in names:
        _cli("generate", name, "--profile", "razor", "--seed", "1", "--out", gen)
        manifest[f"{name}.txt"] = _sha((gen / f"{name}.txt").read_bytes())
        manifest[f"{name}.truth.csv"] = _sha((gen / f"{name}.truth.csv").read_bytes())
        meta = json.loads((gen / f"{name}.json").read_text())
        manifest[f"{name}.json"] = _doc_sha(meta, work)

    est_doc = json.loads(_cli("estimators", "--json"))
    est_names = sorted(e["name"] for e in est_doc) if isinstance(est_doc, list) else sorted(est_doc)
    # 9-axis estimators need a magnetometer, which the Razor's $SFIMU stream does not carry
    nine_axis = (
        {e["name"] for e in est_doc if "mag" in e.get("inputs", ())} if isinstance(est_doc, list) else set()
    )
    est_names = [e for e in est_names if e not in nine_axis]
    for est in est_names:
        doc = json.loads(_cli("score", gen / "pitch55.txt", "-e", est, "--json"))
        manifest[f"score pitch55 -e {est}"] = _doc_sha(doc, work)

    lab = work / "lab"
    _cli("lab", "--out", lab)
    metrics = json.loads((lab / "metrics.json").read_text())
    manifest["lab metrics.json"] = _doc_sha(metrics, work)
    return manifest


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        manifest = snapshot(Path(tmp))
    Path(argv[0]).write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    print(f"{len(manifest)} outputs hashed into {argv[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
