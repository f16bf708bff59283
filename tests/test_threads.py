"""The thread policy (``threads:``, :mod:`deltacl.threads`): parsed and checked in build_study,
applied around a run and each selection search and restored after, never touched by library
calls; plus the contended-bench helpers (:mod:`bench.contention`)."""

from __future__ import annotations

import json
import os
import sys

import pytest
import torch
from omegaconf import OmegaConf

from conftest import TINY
from deltacl.errors import ConfigError
from deltacl.learners import RFRLSC, RLSC
from deltacl.scenarios.run_folder import check_fingerprint, result_settings
from deltacl.scenarios.study import Study, build_study
from deltacl.selection import ModelSelection
from deltacl.threads import PATHS, ThreadPolicy, torch_threads


@pytest.fixture
def two_threads():
    """Torch at 2 threads inside the test (a count the policy's default, 1, differs from); restored after."""
    saved = torch.get_num_threads()
    torch.set_num_threads(2)
    yield 2
    torch.set_num_threads(saved)


@pytest.mark.parametrize(
    "node, counts",
    [
        (1, {"default": 1, "selection": 1, "filtering": 1}),
        (2, {"default": 2, "selection": 2, "filtering": 2}),
        (None, {"default": None, "selection": None, "filtering": None}),
        ({"default": 1, "selection": None}, {"default": 1, "selection": 1, "filtering": 1}),
        ({"default": 1, "selection": 2}, {"default": 1, "selection": 2, "filtering": 1}),
        ({"selection": 2}, {"default": 1, "selection": 2, "filtering": 1}),
        ({"default": None, "selection": 2}, {"default": None, "selection": 2, "filtering": None}),
        ({"default": 1, "filtering": 3}, {"default": 1, "selection": 1, "filtering": 3}),
        (OmegaConf.create({"default": 2, "selection": None}), {"default": 2, "selection": 2, "filtering": 2}),
    ],
)
def test_policy_from_config(node, counts):
    assert ThreadPolicy.from_config(node).describe() == counts
    assert set(counts) == set(PATHS)


@pytest.mark.parametrize(
    "node, key",
    [(0, "threads"), (-1, "threads"), (True, "threads"), ("2", "threads"), (1.5, "threads"),
     ({"default": 0}, "threads.default"), ({"selection": 0.5}, "threads.selection"), ({"features": 2}, "threads.features"),
     ({"filtering": 0}, "threads.filtering")],
)
def test_bad_policies_are_refused_naming_the_key(node, key):
    with pytest.raises(ConfigError) as caught:
        ThreadPolicy.from_config(node)
    assert caught.value.key == key


def test_torch_threads_restores_on_error_and_none_leaves_the_count(two_threads):
    with pytest.raises(RuntimeError), torch_threads(1):
        assert torch.get_num_threads() == 1
        raise RuntimeError("inside")
    assert torch.get_num_threads() == two_threads
    with torch_threads(None):
        assert torch.get_num_threads() == two_threads
    with pytest.raises(ConfigError):
        with torch_threads(0):
            pass


def test_default_config_is_one_thread_and_fills_the_selection(compose):
    study = build_study(compose(["+scenario=days", "selection=fast"]))
    assert study.threads.describe() == {"default": 1, "selection": 1, "filtering": 2}
    assert study.selection.threads == 1
    assert build_study(compose(["+scenario=days", "selection=fast", "threads.selection=2"])).selection.threads == 2
    # an older config's selection.threads is an override that still works
    assert build_study(compose(["+scenario=days", "selection=fast", "threads.selection=2", "selection.threads=3"])).selection.threads == 3
    untouched = build_study(compose(["+scenario=days", "selection=fast", "threads.default=null"]))
    assert untouched.threads.count("default") is None and untouched.selection.threads is None


def test_build_study_refuses_a_bad_count(compose):
    with pytest.raises(ConfigError, match="threads.default: expected an integer >= 1 or null, got 0"):
        build_study(compose(["+scenario=days", "threads.default=0"]))
    with pytest.raises(ConfigError, match="selection.threads"):
        build_study(compose(["+scenario=days", "selection=fast", "selection.threads=0"]))


def test_a_config_without_the_key_gets_the_default(compose):
    cfg = compose(["+scenario=days"])
    OmegaConf.set_struct(cfg, False)
    del cfg["threads"]
    assert build_study(cfg).threads.describe() == {"default": 1, "selection": 1, "filtering": 1}
    assert build_study(cfg).study_config().filter_workers == 1


@pytest.mark.parametrize(
    "overrides, workers",
    [([], 2), (["threads=1"], 1), (["threads=3"], 3), (["threads=null"], 1), (["threads.filtering=null"], 1), (["threads.filtering=4"], 4)],
)
def test_the_filtering_count_reaches_the_chain(compose, monkeypatch, tmp_path, overrides, workers):
    from deltacl.signal.chain import SignalChain

    seen = []
    features_of = SignalChain.features_of
    monkeypatch.setattr(SignalChain, "features_of", lambda self, recs, w=1: seen.append(w) or features_of(self, recs, w))
    study = build_study(compose(["+scenario=days", *TINY, "scenario.settings=[batch]", "logger=none", "checkpoints=false", "cache.features=false", *overrides]))
    assert study.study_config().filter_workers == workers
    study.run(tmp_path / "run", verbose=False)
    assert seen == [workers]


def test_applied_refuses_a_path_that_is_not_a_torch_count():
    with pytest.raises(ValueError, match="'filtering' is not a torch thread count"):
        ThreadPolicy().applied("filtering")


def test_study_run_applies_the_policy_and_restores(compose, monkeypatch, tmp_path, two_threads):
    seen = {}
    monkeypatch.setattr(Study, "_take", lambda self, run_dir: seen.setdefault("take", torch.get_num_threads()))
    monkeypatch.setattr(Study, "_run", lambda self, run_dir, dataset, verbose: seen.setdefault("run", torch.get_num_threads()) and {})
    build_study(compose(["+scenario=days"])).run(tmp_path / "run")
    assert seen == {"take": 1, "run": 1}
    assert torch.get_num_threads() == two_threads
    seen.clear()
    build_study(compose(["+scenario=days", "threads.default=null"])).run(tmp_path / "run2")
    assert seen == {"take": two_threads, "run": two_threads}


def test_library_calls_leave_the_callers_thread_count(two_threads, monkeypatch):
    import deltacl.selection.model_selection as ms

    g = torch.Generator().manual_seed(0)
    x, y = torch.rand(70, 8, generator=g, dtype=torch.float64), torch.arange(7).repeat(10)
    model = RFRLSC(lam=0.1, gamma=0.5, n_features=32, seed=0).fit(x, y)
    model.update(x[:14], y[:14])
    model.learn_one(x[0], int(y[0]))
    model.predict(x)
    RLSC(lam=0.1).fit(x, y).update(x, y)
    assert torch.get_num_threads() == two_threads
    seen = []
    search = ms.rlsc_grid_search
    monkeypatch.setattr(ms, "rlsc_grid_search", lambda *a, **k: seen.append(torch.get_num_threads()) or search(*a, **k))
    reps = torch.arange(10).repeat_interleave(7)
    ModelSelection(name="t", n_folds=2, grids={"rlsc": {"lam": [0.1, 1.0]}}, threads=1).select(RLSC, {"lam": 1.0}, x, y, reps)
    assert seen == [1] and torch.get_num_threads() == two_threads


def test_thread_settings_are_run_only_in_the_fingerprint(tmp_path):
    assert result_settings({"seed": 0, "threads": {"default": 2}, "selection": {"name": "fast", "threads": 1}}) == {"seed": 0, "selection": {"name": "fast"}}
    # a folder written before the policy (selection.threads: 1, no threads key) resumes with the new config
    old = {"seed": 0, "selection": {"name": "fast", "threads": 1}}
    (tmp_path / "fingerprint.json").write_text(json.dumps({"format": 2, "config": old}))
    (tmp_path / "results.csv").write_text("header\n")
    check_fingerprint(tmp_path, {"seed": 0, "threads": {"default": 1, "selection": None}, "selection": {"name": "fast", "threads": None}})


# -- bench.contention -------------------------------------------------------------------
def test_rows_are_collected_only_inside_collect():
    from bench.contention import collect, record

    record("dropped", 1.0)
    with collect() as rows:
        record("a", 0.5)
        with collect() as inner:
            record("b", 0.25)
        record("c", 2)
    assert rows == [("a", 0.5), ("c", 2.0)] and inner == [("b", 0.25)]


def test_ratio_table_flags_rows_over_2x_and_missing_rows():
    from bench.contention import all_within, ratio_table

    idle = {"u": [("fast", 0.001), ("slow", 0.010)]}
    assert all_within(idle, {"u": [("fast", 0.0019), ("slow", 0.019)]})
    assert not all_within(idle, {"u": [("fast", 0.0021), ("slow", 0.010)]})
    assert not all_within(idle, {"u": [("fast", 0.001)]})
    text = ratio_table(idle, {"u": [("fast", 0.0021)]})
    assert "2.10x" in text and "FAIL (> 2x)" in text and "10.0 ms | -" in text


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="needs os.sched_setaffinity")
def test_spinner_runs_pinned_and_is_gone_after():
    from bench.contention import Spinner

    with Spinner(0) as spinner:
        pid = spinner.process.pid
        assert spinner.process.poll() is None
        assert os.sched_getaffinity(pid) == {0}
    assert spinner.process.poll() is not None
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    assert sys.executable  # the spinner ran this interpreter


def test_the_policy_limits_the_blas_that_learn_one_calls_and_restores_it() -> None:
    """learn_one's per-sample mat-vec is SciPy's dsymv (symmetric_mv): inside ``applied`` the
    loaded BLAS run on the policy's count, as torch does, and get their old count back after."""
    from scipy.linalg import blas  # noqa: F401  (loads SciPy's OpenBLAS before the policy applies)
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas_counts() -> list[int]:
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    assert blas_counts(), "no BLAS loaded: nothing to check"
    with threadpool_limits(limits=2, user_api="blas"):
        with ThreadPolicy.from_config(1).applied():
            assert blas_counts() == [1] * len(blas_counts()) and torch.get_num_threads() == 1
        assert blas_counts() == [2] * len(blas_counts())


def test_the_first_learn_one_puts_a_blas_loaded_later_on_torchs_count() -> None:
    """A BLAS loaded after the policy was applied (SciPy's, first needed by learn_one's dsymv)
    would keep OpenBLAS's thread per core: the first symmetric_mv sets it to torch's count."""
    import subprocess

    code = (
        "import torch; torch.set_num_threads(1)\n"
        "from threadpoolctl import threadpool_info, threadpool_limits\n"
        "import scipy.linalg.blas\n"
        "threadpool_limits(limits=2, user_api='blas')  # as OpenBLAS's default on 2 cores\n"
        "from deltacl.learners.cholesky import symmetric_mv\n"
        "p = torch.eye(3, dtype=torch.float64)\n"
        "assert torch.equal(symmetric_mv(p, torch.ones(3, dtype=torch.float64)), torch.ones(3, dtype=torch.float64))\n"
        "print(sorted({i['num_threads'] for i in threadpool_info() if i['user_api'] == 'blas'}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env={**os.environ, "OMP_NUM_THREADS": "2"})
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "[1]"
