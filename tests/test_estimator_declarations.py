"""One definition per estimator, one way to declare it (estimators/registry.py, ``estimator``).

Every built-in is its block form, declared with the plugins' decorator plus ``register=True``:
its defaults are its ``Param``\\ s alone (the block form's keyword parameters have none), its
one-run call is the single block, and a built-in whose signature does not match its Params fails
when its module is imported, before anything is registered.
"""

from __future__ import annotations

import importlib
import inspect
import pickle
import sys

import numpy as np
import pytest

from imusim import estimators
from imusim.estimators.registry import REGISTRY, AttitudeEstimate, Param, SingleBlock, estimator

BUILTINS = sorted(REGISTRY)


@pytest.mark.parametrize("name", BUILTINS)
def test_a_builtin_is_its_block_form_with_the_params_defaults_only(name):
    spec = estimators.get(name)
    assert spec.blocks is not None and spec.func == SingleBlock(spec.blocks)
    sig = inspect.signature(spec.blocks)
    keywords = [q for q in list(sig.parameters.values())[3:] if q.kind is not q.VAR_KEYWORD]
    assert all(q.default is q.empty for q in keywords), name
    declared = {p.name for p in spec.params} | {"block_rows"} | ({"mag_uT"} if spec.uses_mag else set())
    assert {q.name for q in keywords} <= declared
    assert len({p.name for p in spec.params}) == len(spec.params), f"{name}: a Param declared twice"


def test_the_one_run_call_is_the_single_block_with_the_defaults():
    """``madgwick`` on a still, tilted sensor: ``run`` (defaults from the Params), the spec called
    as a function and the single block of the block form given every default are one estimate."""
    n = 200
    t = np.arange(n) / 100.0
    acc = np.tile([0.0, 9.81 * np.sin(0.3), 9.81 * np.cos(0.3)], (n, 1))  # pitch 0.3 rad
    gyro = np.zeros((n, 3))
    spec = estimators.get("madgwick")
    whole = spec.run(t, acc, gyro)
    (block,) = spec.blocks(t, acc, gyro, block_rows=None, beta=0.033, q0=None)
    assert np.array_equal(whole.q_world_sensor, block.q_world_sensor)
    assert np.array_equal(spec(t, acc, gyro).q_world_sensor, whole.q_world_sensor)
    # started on the first sample's tilt; the normalised gradient step then moves q by beta dt
    # per sample whatever the residual, so at rest the pitch stays within ~2 beta dt of it
    pitch = whole.ypr()[:, 1]
    assert pitch[0] == pytest.approx(0.3, abs=1e-12)
    assert np.max(np.abs(pitch - 0.3)) <= 2 * 0.033 * 0.01
    with pytest.raises(ValueError, match="no parameter"):
        spec.run(t, acc, gyro, bta=0.1)


def test_a_registered_spec_pickles_as_its_name():
    for name in BUILTINS:
        assert pickle.loads(pickle.dumps(REGISTRY[name])) is REGISTRY[name]


_BAD = {
    "lacks_a_param": "def bad(t_s, acc_m_s2, gyro_rad_s, *, block_rows):",
    "undeclared_param": "def bad(t_s, acc_m_s2, gyro_rad_s, *, gain, extra, block_rows):",
    "default_in_the_signature": "def bad(t_s, acc_m_s2, gyro_rad_s, *, gain=0.5, block_rows):",
    "no_block_rows": "def bad(t_s, acc_m_s2, gyro_rad_s, *, gain):",
    "too_few_arrays": "def bad(t_s, acc_m_s2, *, gain, block_rows):",
}
_MODULE = """
from imusim.estimators.registry import AttitudeEstimate, Param, estimator

@estimator("_bad_builtin", "a mismatch", params=(Param("gain", 0.5, "-", "a gain"),),
           outputs=("pitch",), block_form=True, register=True)
{signature}
    yield AttitudeEstimate(t_s)
"""


@pytest.mark.parametrize("case", sorted(_BAD))
def test_a_builtin_whose_signature_does_not_match_its_params_fails_at_import(case, tmp_path, monkeypatch):
    (tmp_path / f"_bad_{case}.py").write_text(_MODULE.format(signature=_BAD[case]))
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(TypeError, match="_bad_builtin"):
        importlib.import_module(f"_bad_{case}")
    assert "_bad_builtin" not in REGISTRY
    sys.modules.pop(f"_bad_{case}", None)


def test_a_plugin_may_keep_defaults_and_a_name_registers_once():
    @estimator("_level", "level", params=(Param("gain", 0.5, "-", "unused"),), outputs=("pitch",))
    def level(t_s, acc_m_s2, gyro_rad_s, gain=0.5):
        return AttitudeEstimate(np.asarray(t_s), pitch_rad=np.zeros(len(t_s)))

    assert "_level" not in REGISTRY and level.blocks is None
    with pytest.raises(RuntimeError, match="registered twice"):
        estimator("madgwick", "again", params=(), outputs=("pitch",), block_form=True, register=True)(
            lambda t_s, acc_m_s2, gyro_rad_s, *, block_rows: iter(())
        )
    assert REGISTRY["madgwick"].summary.startswith("Madgwick")


def test_a_plugin_block_form_runs_whole_as_its_single_block():
    """A user's block form (running mean of the accelerometer's y over the whole record, its state
    the sum and count so far): the one-run call is its single block, and blocks of 3 rows give
    the same numbers."""

    @estimator(
        "_mean_y",
        "running mean",
        params=(Param("scale", 1.0, "-", "gain"),),
        outputs=("pitch",),
        block_form=True,
    )
    def mean_y(t_s, acc_m_s2, gyro_rad_s, *, scale, block_rows):
        step = len(t_s) if block_rows is None else block_rows
        total, count = 0.0, 0
        for lo in range(0, len(t_s), step):
            a = np.asarray(acc_m_s2)[lo : lo + step, 1]
            sums = total + np.cumsum(a)
            counts = count + np.arange(1, len(a) + 1)
            total, count = float(sums[-1]), int(counts[-1])
            yield AttitudeEstimate(np.asarray(t_s)[lo : lo + step], pitch_rad=scale * sums / counts)

    t = np.arange(10.0)
    acc = np.column_stack([np.zeros(10), np.arange(10.0), np.ones(10)])
    whole = mean_y.run(t, acc, np.zeros((10, 3)))
    assert np.allclose(whole.pitch_rad, np.arange(10.0) / 2.0)  # mean of 0..k is k/2
    parts = list(mean_y.run_blocks(t, acc, np.zeros((10, 3)), block_rows=3))
    assert [len(p.t_s) for p in parts] == [3, 3, 3, 1]
    assert np.array_equal(np.concatenate([p.pitch_rad for p in parts]), whole.pitch_rad)
