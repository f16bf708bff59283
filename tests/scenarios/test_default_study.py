"""The default study (synthetic DELTA-size data, RF-RLSC): incremental beats batch later on.

This checks the direction the paper reports (SPEC §7), not a tuned number: on days after
the first, where the synthetic day-to-day shift acts, the exactly updated model must be
more accurate than the never-updated one.
"""

from __future__ import annotations

import numpy as np
import pytest

from deltacl.app import run


@pytest.mark.slow
def test_default_run_incremental_beats_batch_on_later_days(tmp_path, capsys, compose):
    summary = run(compose(["+scenario=days", "progress=false"]), tmp_path)
    batch = np.array(summary["settings"]["batch"]["per_day"])
    incremental = np.array(summary["settings"]["incremental"]["per_day"])
    assert len(batch) == len(incremental) == 6
    assert batch[0] == pytest.approx(incremental[0])  # same model on day 1
    assert incremental[1:].mean() > batch[1:].mean() + 0.02
    assert (incremental[1:] >= batch[1:] - 0.01).all()
    out = capsys.readouterr().out
    assert "batch" in out and "incremental" in out
    for name in ("results.csv", "summary.json", "config.yaml"):
        assert (tmp_path / name).is_file()
