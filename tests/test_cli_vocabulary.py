"""The command line's one option vocabulary (docs/cli.md, "One vocabulary"), held over every
command's parser; its hidden aliases; "did you mean" for misspelt commands, options and choices."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from imusim.cli import build_parser, main
from imusim.cli._options import VOCABULARY, did_you_mean

DOC = Path(__file__).resolve().parents[1] / "docs" / "cli.md"
VALUE_METAVAR = {
    "estimator": "NAME",
    "param": "KEY=VALUE",
    "plot": "PNG",
    "runs": "N",
    "jobs": "N",
    "seed": "N",
}
FLAGS = ("json", "force")


def _doc_table() -> dict[tuple[str, ...], set[str]]:
    """docs/cli.md's table: the spellings of each row -> the commands its last column names."""
    section = DOC.read_text().split("## One vocabulary", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        m = re.match(r"^\| `([^`]+)` \|", line)
        if m:
            rows[tuple(m.group(1).split("/"))] = set(re.findall(r"`([a-z-]+)`", line.rsplit("|", 2)[1]))
    return rows


def _commands():
    return sorted(build_parser()._command_parsers.items())


def test_the_documented_table_is_the_code_vocabulary():
    table = _doc_table()
    assert set(table) == {spellings for spellings, _ in VOCABULARY.values()}
    commands = _commands()
    for spellings, _ in VOCABULARY.values():
        having = {n for n, p in commands if any(set(a.option_strings) == set(spellings) for a in p._actions)}
        assert table[spellings] == having, f"docs/cli.md's commands for {'/'.join(spellings)}"


@pytest.mark.parametrize("name,parser", _commands(), ids=[n for n, _ in _commands()])
def test_every_command_spells_a_concept_as_the_vocabulary_does(name, parser):
    for concept, (spellings, dest) in VOCABULARY.items():
        for action in parser._actions:
            visible = set(action.option_strings)
            if not (visible & set(spellings) or action.dest == dest):
                continue
            assert visible == set(spellings), f"{name}: {sorted(visible)} is {concept}: {spellings}"
            assert action.dest == dest, f"{name} {spellings}: dest {action.dest}"
            if concept in VALUE_METAVAR:
                assert action.metavar == VALUE_METAVAR[concept], f"{name} {spellings}: {action.metavar}"
            if concept in FLAGS:
                assert action.nargs == 0 and action.default is False, f"{name} {spellings} is a flag"


def test_single_estimator_commands_require_e():
    for name, parser in _commands():
        for action in parser._actions:
            if action.dest == "estimator" and action.nargs is None:
                assert action.required, f"{name}: -e must be required (docs/cli.md)"
    sweep = build_parser()._command_parsers["sweep"]
    with pytest.raises(SystemExit) as exc:
        sweep.parse_args(["f.txt", "--out", "d"])
    assert exc.value.code == 2


def test_old_spellings_are_hidden_aliases():
    parser = build_parser()
    args = parser.parse_args(["spectrum", "f.txt", "--out", "a.png"])
    assert args.plot == "a.png"
    args = parser.parse_args(["fit-profile", "s.txt", "--output", "p.toml"])
    assert args.out == "p.toml"
    for name, hidden in (("spectrum", "--out"), ("fit-profile", "--output")):
        assert hidden not in parser._command_parsers[name].format_help()


@pytest.mark.parametrize(
    "argv,hint",
    [
        (["scor", "x.txt"], "did you mean score?"),
        (["score", "x.txt", "-e", "kalman", "--profle", "razor"], "did you mean --profile?"),
        (["vibration-study", "--mount", "sofft"], "did you mean soft?"),
        (["spectrum", "x.txt", "--jsn"], "did you mean --json?"),
        (["score", "x.txt", "--estimatr", "kalman"], "did you mean --estimator?"),
    ],
)
def test_did_you_mean(argv, hint, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert hint in capsys.readouterr().err


def test_no_suggestion_for_an_unrelated_word():
    assert did_you_mean("--zzzzqq", ["--profile", "--json"]) == ""


def test_vibration_study_resolves_a_users_estimator_before_simulating(tmp_path, monkeypatch, capsys):
    # a MODULE:FUNCTION reference used to end in "internal error: KeyError"; an unknown one must
    # now be the resolver's message (exit 1) and come before any simulation
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "my_est_vib.py").write_text("def f(t_s, acc_m_s2, gyro_rad_s):\n    raise RuntimeError\n")
    assert main(["vibration-study", "-e", "my_est_vib:nosuch", "--mount", "rigid"]) == 1
    err = capsys.readouterr().err
    assert "KeyError" not in err and "nosuch" in err
    sys.modules.pop("my_est_vib", None)


def test_vibration_study_scores_a_users_estimator_like_the_builtin_it_copies(tmp_path, monkeypatch):
    # the user's function is the accelerometer tilt, which the registered 'tilt' also is: on the
    # same stream both must score the same inclination RMSE. The study's 16 kHz flights are
    # replaced by a stand run of the same length (what is under test is the estimator's path).
    from imusim.analysis.studies import vibration_study as vs
    from imusim.pipeline.memory import run

    done = run("static", "razor", seed=3, duration_s=8.0)
    monkeypatch.setattr(
        vs, "_run_sensor", lambda sc, prof, seed: (done.stream, done.truth, [0, 0, 0], 1, 1e-3)
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "my_tilt_vib.py").write_text(
        "import numpy as np\n"
        "from imusim.estimators.registry import AttitudeEstimate\n\n\n"
        "def acc_tilt(t_s, acc_m_s2, gyro_rad_s):\n"
        "    pitch = np.arctan2(acc_m_s2[:, 1], acc_m_s2[:, 2])\n"
        "    roll = np.arctan2(-acc_m_s2[:, 0], np.hypot(acc_m_s2[:, 1], acc_m_s2[:, 2]))\n"
        "    return AttitudeEstimate(t_s, pitch_rad=pitch, roll_rad=roll)\n"
    )
    (case,) = vs.run_study([0.0], ["rigid"], estimators=["tilt", "my_tilt_vib:acc_tilt"], duration_s=8.0)
    mine, builtin = case.inclination_rmse_deg["my_tilt_vib:acc_tilt"], case.inclination_rmse_deg["tilt"]
    assert mine is not None and mine == pytest.approx(builtin, rel=1e-9)
    sys.modules.pop("my_tilt_vib", None)
