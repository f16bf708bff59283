"""RMS windows, min-max normalization and the whole offline chain."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import scipy.signal
import torch

from conftest import make_recording
from deltacl.errors import ConfigError
from deltacl.signal.chain import SignalChain
from deltacl.signal.normalize import MinMaxStats
from deltacl.signal.windows import RMSWindows, n_windows


def reference_rms(x: np.ndarray, window: int, hop: int) -> np.ndarray:
    starts = range(0, x.shape[0] - window + 1, hop)
    return np.stack([np.sqrt(np.mean(x[s : s + window] ** 2, axis=0)) for s in starts])


def test_rms_matches_a_direct_loop():
    x = np.random.default_rng(0).standard_normal((4000, 6))
    got = RMSWindows(400, 100)(torch.from_numpy(x)).numpy()
    assert got.shape == (37, 6)  # (2000 - 200) / 50 + 1 windows of a DELTA repetition
    assert np.allclose(got, reference_rms(x, 400, 100), rtol=1e-12)
    assert n_windows(4000, 400, 100) == 37 and n_windows(399, 400, 100) == 0


def test_rms_window_longer_than_signal_is_a_config_error():
    with pytest.raises(ConfigError, match="preprocessing.chain.window_ms"):
        RMSWindows(400, 100)(torch.zeros(300, 2))


def test_chain_matches_scipy_per_repetition():
    rec = make_recording(n_classes=2, n_repetitions=3, rep_samples=1000, fs=1000.0)
    chain = SignalChain(mode="zero_phase", band_high=450.0)
    feats = chain.features(rec)
    sos = chain.sos(rec.fs, rec.powerline).numpy()
    expected = []
    for seg, x in rec.iter_segments():
        filtered = scipy.signal.sosfiltfilt(sos, x.numpy().astype(np.float64), axis=0)
        expected.append(reference_rms(filtered, 200, 50))
    assert feats.features.shape == (2 * 3 * 17, 4)
    assert np.allclose(feats.features.numpy(), np.concatenate(expected), rtol=1e-6)
    assert feats.labels.tolist() == sum([[c] * 17 * 3 for c in range(2)], [])
    assert feats.repetitions.tolist() == sum([[r] * 17 for _ in range(2) for r in range(3)], [])


def test_causal_chain_filters_each_run_from_its_steady_state():
    rec = make_recording(n_classes=2, n_repetitions=2, rep_samples=800, fs=1000.0)
    chain = SignalChain(mode="causal", band_high=450.0)
    sos = chain.sos(rec.fs, rec.powerline).numpy()
    filtered = chain.filtered(rec).numpy()
    for start, stop in rec.runs():
        x = rec.emg[start:stop].numpy().astype(np.float64)
        zi = scipy.signal.sosfilt_zi(sos)[:, :, None] * x[0][None, None, :]
        ref, _ = scipy.signal.sosfilt(sos, x, axis=0, zi=zi)
        assert np.allclose(filtered[start:stop], ref, rtol=1e-6, atol=1e-9)


def test_windows_never_straddle_repetitions():
    # One continuous run holding two repetitions of 500 samples each: windows stay inside each.
    rec = make_recording(n_classes=1, n_repetitions=2, rep_samples=500, fs=1000.0)
    rec = type(rec)(**{**{f: getattr(rec, f) for f in ("subject", "day", "emg", "labels", "repetitions", "fs", "powerline", "class_names")}, "run_starts": (0,)})
    feats = SignalChain(band_high=450.0).features(rec)
    assert len(feats) == 2 * n_windows(500, 200, 50)


def test_window_longer_than_a_repetition_is_refused():
    rec = make_recording(rep_samples=150, fs=1000.0)
    with pytest.raises(ConfigError, match="window_ms"):
        SignalChain(band_high=450.0).features(rec)


def test_window_must_be_whole_samples_unless_rounding_is_on():
    with pytest.raises(ConfigError, match=r"preprocessing\.chain\.hop_ms: .*round_to_samples=true"):
        SignalChain(hop_ms=50.3, round_to_samples=False).window_samples(1000.0)
    chain = SignalChain(hop_ms=50.3)  # the default rounds, and says what it used
    assert chain.window_samples(1000.0) == (200, 50) and chain.effective_ms(1000.0) == (200.0, 50.0)
    assert SignalChain().window_samples(512.0) == (104, 26)  # the hop rounded, the window a whole number of hops
    assert SignalChain().window_samples(250.0) == (48, 12) and SignalChain().window_samples(2048.0) == (408, 102)
    assert SignalChain(window_ms=150.0, hop_ms=40.0).window_samples(1000.0) == (150, 40)  # whole lengths kept as set
    with pytest.raises(ConfigError, match=r"preprocessing\.chain\.window_ms"):
        SignalChain(window_ms=0.5).window_samples(200.0)  # rounds to 0 samples


def test_unknown_mode_is_refused():
    with pytest.raises(ConfigError, match=r"preprocessing\.chain\.mode"):
        SignalChain(mode="acausal")


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"band_low": float("inf")}, "band_low"), ({"band_high": float("nan")}, "band_high"), ({"band_high": "high"}, "band_high"),
        ({"notch_quality": 0.0}, "notch_quality"), ({"band_order": 2.5}, "band_order"), ({"window_ms": -1}, "window_ms"),
        ({"round_to_samples": "yes"}, "round_to_samples"),
    ],
)
def test_bad_chain_values_name_their_key(kwargs, key):
    with pytest.raises(ConfigError, match=rf"preprocessing\.chain\.{key}"):
        SignalChain(**kwargs)


def test_auto_upper_edge_high_pass_only_and_no_notch_without_mains():
    rec = make_recording(rep_samples=400, fs=1000.0)
    auto = SignalChain()  # band_high auto = min(500, 0.45 fs) = 450 Hz at 1 kHz
    assert auto.band_edges(1000.0) == (20.0, 450.0) and auto.band_edges(512.0) == (20.0, 230.4)
    assert np.allclose(auto.sos(1000.0, 50.0).numpy(), SignalChain(band_high=450.0).sos(1000.0, 50.0).numpy())
    high_pass = SignalChain(band_high=None, notch_quality=None)
    expected = scipy.signal.butter(4, 20.0, btype="highpass", fs=1000.0, output="sos")
    assert np.allclose(high_pass.sos(1000.0, None).numpy(), expected)
    assert high_pass.features(rec).features.shape[1] == rec.n_channels
    with pytest.raises(ConfigError, match=r"preprocessing\.chain\.notch_quality: expected null \(no notch\)"):
        SignalChain().check(1000.0, None)  # a notch needs the mains frequency


def test_minmax_maps_fit_data_to_unit_range_and_keeps_outliers():
    x = torch.tensor([[1.0, 10.0], [3.0, 20.0], [2.0, 15.0]])
    stats = MinMaxStats.fit(x)
    y = stats.apply(x)
    assert torch.allclose(y.min(0).values, torch.zeros(2)) and torch.allclose(y.max(0).values, torch.ones(2))
    assert torch.allclose(stats.apply(torch.tensor([[5.0, 0.0]])), torch.tensor([[2.0, -1.0]]))  # not clipped


def test_minmax_dead_channel_warns_and_maps_to_zero():
    x = torch.tensor([[1.0, 7.0], [3.0, 7.0]])
    with pytest.warns(UserWarning, match=r"channels \[1\]"):
        stats = MinMaxStats.fit(x, "day 3")
    assert stats.dead_channels() == [1]
    assert torch.equal(stats.apply(x)[:, 1], torch.zeros(2))


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"mode": "causal", "band_high": 450.0, "window_ms": 150.0, "hop_ms": 25.0},
        {"notch_quality": None, "band_high": None, "band_order": 2, "round_to_samples": False},
        {"band_low": 10.0, "band_high": "auto", "notch_quality": 20.0},
    ],
)
def test_from_description_inverts_describe(kwargs):
    chain = SignalChain(**kwargs)
    again = SignalChain.from_description(chain.describe())
    assert again.describe() == chain.describe()
    assert torch.equal(again.sos(2000.0, 50.0), chain.sos(2000.0, 50.0))
    assert again.window_samples(512.0) == chain.window_samples(512.0) if chain.round_to_samples else True


def test_from_description_of_an_old_checkpoint_never_rounds_and_checks_values():
    old = {k: v for k, v in SignalChain().describe().items() if k != "round_to_samples"}  # deltacl 0.1
    assert SignalChain.from_description(old).round_to_samples is False
    with pytest.raises(ConfigError, match="preprocessing.chain.hop_ms"):
        SignalChain.from_description({**old, "hop_ms": -1.0})
    with pytest.raises(TypeError, match="band"):
        SignalChain.from_description({**old, "band": 20.0})
    with pytest.raises(KeyError):
        SignalChain.from_description({k: v for k, v in old.items() if k != "window_ms"})


def test_streaming_rms_blocks_equal_the_offline_windows():
    x = torch.from_numpy(np.random.default_rng(1).standard_normal((1200, 3)))
    rms = RMSWindows(400, 100)
    blocks = torch.stack([rms.block_power(x[a : a + 100]) for a in range(0, 1200, 100)])
    streamed = torch.stack([rms.of_blocks(blocks[i - 4 : i]) for i in range(4, 13)])
    assert torch.allclose(streamed, rms(x), rtol=1e-12, atol=0)


@pytest.mark.parametrize(("window", "hop"), [(400, 100), (350, 100), (37, 5), (7, 7)])
def test_rms_both_forms_match_a_direct_loop(window: int, hop: int) -> None:
    """Hop-block powers when ``window % hop == 0`` (as the device), frames otherwise: both == the loop."""
    x = np.random.default_rng(window).standard_normal((1234, 5))
    got = RMSWindows(window, hop)(torch.from_numpy(x)).numpy()
    assert got.shape == (n_windows(1234, window, hop), 5)
    assert np.allclose(got, reference_rms(x, window, hop), rtol=1e-12, atol=0)


def _runs_of_two_lengths() -> "Recording":
    """Two runs of 1700 samples holding two segments each, then three runs of 900: batches of
    equal-length runs, segments that do not start a run, and an unlabeled stretch."""
    from deltacl.data.recording import Recording

    rng = np.random.default_rng(3)
    lengths = [1700, 1700, 900, 900, 900]
    labels, reps = [], []
    for k, n in enumerate(lengths):
        if n == 1700:  # two holds in one run: class 0 then class 1, a gap of unlabeled samples first
            labels += [-1] * 100 + [0] * 800 + [1] * 800
            reps += [k] * n
        else:
            labels += [2] * n
            reps += [k] * n
    starts = tuple(int(s) for s in np.cumsum([0] + lengths[:-1]))
    emg = torch.from_numpy((rng.standard_normal((sum(lengths), 3)) * [1.0, 5.0, 0.2]).astype(np.float32))
    return Recording("S1", 0, emg, torch.tensor(labels), torch.tensor(reps), fs=1000.0, powerline=50.0,
                     class_names=("a", "b", "c"), source="<runs of two lengths>", run_starts=starts)


@pytest.mark.parametrize("mode", ["zero_phase", "causal"])
def test_features_do_not_depend_on_the_batching(monkeypatch: pytest.MonkeyPatch, mode: str) -> None:
    """One run per batch, every run of a length in one batch, and scipy per run then RMS per
    segment: the same windows (the batch bookkeeping maps every segment to its run and rows)."""
    import deltacl.signal.chain as chain_module

    rec = _runs_of_two_lengths()
    chain = SignalChain(mode=mode, band_high=450.0)
    monkeypatch.setattr(chain_module, "BATCH_BYTES", 1)  # one run a batch
    one = chain.features(rec)
    monkeypatch.setattr(chain_module, "BATCH_BYTES", 1 << 30)  # all runs of a length together
    together = chain.features(rec)
    assert torch.equal(one.labels, together.labels) and torch.equal(one.repetitions, together.repetitions)
    assert torch.allclose(one.features, together.features, rtol=1e-13, atol=0)
    sos = chain.sos(rec.fs, rec.powerline).numpy()
    filtered = np.empty(rec.emg.shape)
    for start, stop in rec.runs():
        x = rec.emg[start:stop].numpy().astype(np.float64)
        if mode == "zero_phase":
            filtered[start:stop] = scipy.signal.sosfiltfilt(sos, x, axis=0)
        else:
            zi = scipy.signal.sosfilt_zi(sos)[:, :, None] * x[0][None, None, :]
            filtered[start:stop] = scipy.signal.sosfilt(sos, x, axis=0, zi=zi)[0]
    expected = np.concatenate([reference_rms(filtered[s.start : s.stop], 200, 50) for s in rec.segments()])
    assert [s.label for s in rec.segments()] == [0, 1, 0, 1, 2, 2, 2]
    assert np.allclose(one.features.numpy(), expected, rtol=1e-9, atol=0)
    assert one.labels.tolist() == sum([[s.label] * n_windows(s.length, 200, 50) for s in rec.segments()], [])


# -- several recordings at a time (SignalChain.features_of; threads.filtering) -------------
def _days(n: int = 5) -> list:
    return [make_recording(n_classes=2, n_repetitions=3, rep_samples=1200, fs=2000.0, day=d, seed=d) for d in range(n)]


@pytest.mark.parametrize("mode", ["zero_phase", "causal"])
def test_features_of_in_threads_equals_one_at_a_time_in_order(mode: str) -> None:
    recs, chain = _days(), SignalChain(mode=mode)
    alone = [chain.features(r) for r in recs]
    for workers in (1, 2, 3, 8):
        got = chain.features_of(recs, workers)
        assert [g.source for g in got] == [r.source for r in recs]
        for a, g in zip(alone, got, strict=True):
            assert torch.equal(a.features, g.features) and torch.equal(a.labels, g.labels) and torch.equal(a.repetitions, g.repetitions)
    assert chain.features_of([], 2) == []
    for bad in (0, 2.5, True, "2"):
        with pytest.raises(ValueError, match=f"workers must be an integer >= 1, got {bad!r}"):
            chain.features_of(recs, bad)


def test_features_of_recordings_at_two_rates_compiles_each_filter_once() -> None:
    recs = [make_recording(n_classes=2, n_repetitions=3, rep_samples=1200, fs=fs, day=d, seed=d) for d, fs in enumerate([2000.0, 1000.0] * 3)]
    chain = SignalChain(band_high=450.0)
    got = chain.features_of(recs, 3)
    assert all(torch.equal(g.features, chain.features(r).features) for g, r in zip(got, recs, strict=True))
    assert chain._compiled_filter_for(1000.0, 50.0) is not chain._compiled_filter_for(2000.0, 50.0)


@pytest.mark.parametrize("n", [3000, 3001, 4032])  # a short first/last block, or none
def test_the_compiled_filter_gives_the_eager_numbers_bit_for_bit(n: int) -> None:
    """The chain runs the compiled filter; the eager module (and the controller's block) the same
    ops: cached features are the same whichever computed them."""
    chain = SignalChain()
    eager, compiled = chain.filter_for(2000.0, 50.0), chain._compiled_filter_for(2000.0, 50.0)
    assert isinstance(compiled, torch.jit.ScriptModule) and compiled is chain._compiled_filter_for(2000.0, 50.0)  # compiled once
    x = torch.randn(n, 7, generator=torch.Generator().manual_seed(n), dtype=torch.float64)
    ref = scipy.signal.sosfiltfilt(eager.sos.numpy(), x.numpy(), axis=0)
    for _ in range(3):  # TorchScript optimizes the graph after its first calls
        y = compiled.zero_phase(x)
        assert torch.equal(y, eager.zero_phase(x))
        assert torch.equal(compiled.causal(x)[0], eager.causal(x)[0])
    assert np.abs(y.numpy() - ref).max() <= 1e-12 * np.abs(ref).max()


def test_features_of_raises_the_first_failing_recording_in_order() -> None:
    """Day 1 fails after day 3 has failed: the error is still day 1's, as one at a time."""
    import time

    class SlowDayOne(SignalChain):
        def features(self, recording):
            if recording.day == 1:
                time.sleep(0.3)
            return super().features(recording)

    recs = _days(4)
    recs[1], recs[3] = (make_recording(n_classes=2, n_repetitions=3, rep_samples=300, fs=2000.0, day=d, seed=d) for d in (1, 3))  # 150 ms < the window
    for workers in (1, 2, 4):
        with pytest.raises(ConfigError, match="<test day 1>"):
            SlowDayOne().features_of(recs, workers)


def test_features_of_runs_in_worker_threads_on_one_torch_thread_each_and_cancels_on_failure() -> None:
    import threading
    import time

    from deltacl.signal.chain import WORKER_PREFIX
    from deltacl.threads import torch_threads

    ran: list[tuple[int, str, int]] = []

    class SlowChain(SignalChain):
        def features(self, recording):
            ran.append((recording.day, threading.current_thread().name, torch.get_num_threads()))
            if recording.day == 0:
                raise RuntimeError("day 0 is broken")
            time.sleep(0.3)  # the others are slow: the failure is seen while they run
            return super().features(recording)

    with torch_threads(2), pytest.raises(RuntimeError, match="day 0 is broken"):
        SlowChain().features_of(_days(6), 2)
    assert all(name.startswith(WORKER_PREFIX) and count == 1 for _, name, count in ran)
    assert len(ran) <= 3, f"recordings not yet started when day 0 failed must be cancelled: ran {sorted(d for d, _, _ in ran)}"


def test_the_worker_threads_openmp_teams_are_one_thread_whatever_the_default() -> None:
    """A new thread takes OpenMP's default count (OMP_NUM_THREADS, else one per core), not
    torch's: each worker must set it. In a process whose default is 2 and whose caller runs 2."""
    import subprocess
    import sys

    code = (
        "import torch\n"
        "from pathlib import Path\n"
        "from threadpoolctl import threadpool_info\n"
        "from conftest import make_recording\n"
        "from deltacl.signal.chain import SignalChain\n"
        "lib = Path(torch.__file__).parent\n"
        "seen = []\n"
        "class C(SignalChain):\n"
        "    def features(self, r):\n"
        "        seen.append([i['num_threads'] for i in threadpool_info() if i['internal_api'] == 'openmp' and lib in Path(i['filepath']).parents])\n"
        "        return super().features(r)\n"
        "torch.set_num_threads(2)\n"
        "C().features_of([make_recording(fs=2000.0, rep_samples=1200, day=d) for d in range(3)], 2)\n"
        "print(seen)\n"
    )
    env = {**os.environ, "OMP_NUM_THREADS": "2"}
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=Path(__file__).parents[1], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    seen = eval(out.stdout.strip().splitlines()[-1])
    if not any(seen):
        pytest.skip("torch's OpenMP runtime is not visible to threadpoolctl")
    assert seen == [[1]] * 3


def test_without_torchscript_the_eager_filter_runs_with_a_warning(monkeypatch: pytest.MonkeyPatch) -> None:
    import deltacl.signal.chain as chain_module

    recs, chain = _days(2), SignalChain()
    expected = [chain.features(r).features for r in recs]

    def no_torchscript(module):
        raise RuntimeError("TorchScript is not available")

    chain_module._compiled_filter.cache_clear()
    monkeypatch.setattr(torch.jit, "script", no_torchscript)
    try:
        with pytest.warns(RuntimeWarning, match="runs eagerly .*TorchScript is not available"):
            got = chain.features_of(recs, 2)
        assert not isinstance(chain._compiled_filter_for(2000.0, 50.0), torch.jit.ScriptModule)
    finally:
        chain_module._compiled_filter.cache_clear()  # the next caller compiles again
    assert all(torch.equal(g.features, e) for g, e in zip(got, expected, strict=True))
