"""Stream summaries accumulated block by block equal numpy on the whole stream."""

import numpy as np
import pytest

from imusim.formats.razor import iter_razor_chunks, read_razor
from imusim.analysis.signals.stream_stats import StreamSummary
from imusim.core.types import ImuStream


def test_blockwise_summary_equals_whole_file(real_static):
    s = read_razor(real_static)
    dt = np.diff(s.t_s)
    summ = StreamSummary()
    for chunk in iter_razor_chunks(real_static, block_bytes=3001):
        summ.add(chunk)
    d = summ.as_dict()
    assert d["samples"] == len(s)
    # host timestamps have whole microseconds: the histogram median is exact in microseconds
    # (float differences of Unix-time doubles carry ~0.2 us of representation error)
    dt_us = np.rint(dt * 1e6)
    assert d["dt_ms"]["median"] == pytest.approx(np.median(dt_us) / 1e3, abs=1e-9)
    assert d["dt_ms"]["median"] == pytest.approx(np.median(dt) * 1e3, abs=1e-3)
    assert d["dt_ms"]["std"] == pytest.approx(np.std(dt) * 1e3, rel=1e-9)
    assert d["dt_ms"]["min"] == pytest.approx(dt.min() * 1e3, rel=1e-12)
    assert d["dt_ms"]["max"] == pytest.approx(dt.max() * 1e3, rel=1e-12)
    counts = np.column_stack([s.acc_counts, s.gyro_counts]).astype(float)
    for i, ch in enumerate(["acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z"]):
        assert d["counts"][ch]["mean"] == pytest.approx(counts[:, i].mean(), rel=1e-12)
        assert d["counts"][ch]["std"] == pytest.approx(counts[:, i].std(ddof=1), rel=1e-9)


@pytest.mark.parametrize("steps_s", [[0.01, 2.5, 0.003, 0.02, 1.2], [0.01, 2.5, 0.003, 0.02]])
def test_median_with_long_gaps_odd_and_even(steps_s):
    t = 100.0 + np.cumsum(np.r_[0.0, steps_s])
    z = np.zeros((len(t), 3))
    summ = StreamSummary()
    summ.add(ImuStream(t[:2], z[:2], z[:2]))
    summ.add(ImuStream(t[2:], z[2:], z[2:]))
    assert summ.as_dict()["dt_ms"]["median"] == pytest.approx(np.median(np.diff(t)) * 1e3, abs=1e-6)
