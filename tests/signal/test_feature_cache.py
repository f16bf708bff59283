"""The feature cache: a hit returns exactly the windows the chain computes, every part of the key
invalidates, a corrupt entry is recomputed with a warning, the folder stays bounded, and a
study run through the cache gives the rows of an uncached one."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest
import torch

import deltacl
import deltacl.signal.feature_cache as fc
from conftest import TINY
from deltacl.data.synthetic import SyntheticDelta
from deltacl.errors import ConfigError
from deltacl.scenarios.study import build_study
from deltacl.signal.chain import SignalChain
from deltacl.signal.feature_cache import FeatureCache, cache_from_config, subject_features

SMALL = dict(n_days=2, fs=1000.0, repetition_s=0.5, n_repetitions=2)
CHAIN = dict(band_high=450.0)


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> SyntheticDelta:
    return SyntheticDelta(tmp_path_factory.mktemp("data"), **SMALL)


def cached(data, cache, chain=None):
    return subject_features(data, "P01", chain or SignalChain(**CHAIN), cache).windows()


def same(a, b) -> bool:
    return all(torch.equal(x.features, y.features) and torch.equal(x.labels, y.labels) and torch.equal(x.repetitions, y.repetitions) and (x.day, x.subject, x.source, x.class_names) == (y.day, y.subject, y.source, y.class_names) for x, y in zip(a, b, strict=True))


def test_a_hit_is_exactly_the_chain_features_and_reads_no_raw_emg(data, tmp_path, monkeypatch):
    reference = [SignalChain(**CHAIN).features(r) for r in data.load_subject("P01")]
    cache = FeatureCache(tmp_path, {"n": 1})
    assert same(cached(data, cache), reference)
    monkeypatch.setattr(type(data), "load_subject", lambda self, s: pytest.fail("a hit must not read the recordings"))
    again = subject_features(data, "P01", SignalChain(**CHAIN), cache)
    assert same(again.windows(), reference) and (cache.stats.hits, cache.stats.misses, cache.stats.days_read) == (1, 1, 2)
    assert [i.fs for i in again.infos] == [1000.0, 1000.0] and again.infos[0].n_classes == 7


def test_the_entry_is_plain_tensors(data, tmp_path):
    cache = FeatureCache(tmp_path)
    cached(data, cache)
    (entry,) = tmp_path.glob("*.pt")
    loaded = torch.load(entry, weights_only=True)
    assert loaded["format"] == fc.FORMAT_VERSION and loaded["days"][0]["features"].dtype == torch.float64


@pytest.mark.parametrize(
    "change",
    [dict(window_ms=100.0), dict(hop_ms=25.0), dict(mode="causal"), dict(band_low=30.0), dict(band_order=2), dict(notch_quality=None), dict(round_to_samples=False), dict(band_high=400.0)],
    ids=lambda c: next(iter(c)),
)
def test_every_chain_setting_is_in_the_key(data, tmp_path, change):
    cache = FeatureCache(tmp_path)
    cached(data, cache)
    chain = SignalChain(**{**CHAIN, **change})
    assert same(cached(data, cache, chain), [chain.features(r) for r in data.load_subject("P01")])
    assert cache.stats.misses == 2


def test_the_block_length_is_not_in_the_key(data, tmp_path):
    cache = FeatureCache(tmp_path)
    cached(data, cache)
    cached(data, cache, SignalChain(**CHAIN, block=64))  # speed only: results do not depend on it
    assert cache.stats.hits == 1


def key_parts_changed(data, tmp_path, monkeypatch, part: str) -> FeatureCache:
    cache = FeatureCache(tmp_path, {"fs": 1000.0})
    cached(data, cache)
    if part == "dataset":
        cache.dataset_config = {"fs": 2000.0}
    elif part == "version":
        monkeypatch.setattr(deltacl, "__version__", "9.9.9")
    elif part == "format":
        monkeypatch.setattr(fc, "FORMAT_VERSION", fc.FORMAT_VERSION + 1)
    elif part == "code":
        monkeypatch.setattr(fc, "code_digest", lambda extra=None: "other code")
    elif part == "subject":
        monkeypatch.setattr(fc, "_file_identity", lambda d, s, c: {"files": [], "dataset": c, "subject": "P02"})
    cached(data, cache)
    return cache


@pytest.mark.parametrize("part", ["dataset", "version", "format", "code", "subject"])
def test_every_other_key_part_invalidates(data, tmp_path, monkeypatch, part):
    assert key_parts_changed(data, tmp_path, monkeypatch, part).stats.misses == 2


def test_a_changed_file_misses_by_content_and_by_mtime(tmp_path):
    data = SyntheticDelta(tmp_path / "data", **SMALL)
    cache = FeatureCache(tmp_path / "features")
    cached(data, cache)
    day1 = data.day_files("P01")[1]
    st = day1.stat()
    os.utime(day1, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # touched: same bytes, new mtime
    cached(data, cache)
    assert cache.stats.misses == 2
    other = SyntheticDelta(tmp_path / "other", **{**SMALL, "seed": 1})
    day1.write_bytes(other.day_files("P01")[1].read_bytes())  # other content, same size
    os.utime(day1, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # even with the mtime of the cached entry
    windows = cached(data, cache)
    assert cache.stats.misses == 3
    assert same(windows, [SignalChain(**CHAIN).features(r) for r in data.load_subject("P01")])


class InMemory:
    """A data set without ``day_files``: the key is the loaded content."""

    def __init__(self, recordings):
        self.recordings = recordings

    def subjects(self):
        return ["P01"]

    def load_subject(self, subject):
        return self.recordings


def test_a_dataset_without_files_is_keyed_by_content(data, tmp_path):
    from dataclasses import replace

    recordings = data.load_subject("P01")
    cache = FeatureCache(tmp_path)
    cached(InMemory(recordings), cache)
    cached(InMemory(recordings), cache)
    assert (cache.stats.hits, cache.stats.misses) == (1, 1)
    emg = recordings[1].emg.clone()
    emg[100, 3] += 1.0  # one sample of one channel
    changed = [recordings[0], replace(recordings[1], emg=emg)]
    assert same(cached(InMemory(changed), cache), [SignalChain(**CHAIN).features(r) for r in changed])
    assert cache.stats.misses == 2


@pytest.mark.parametrize("damage", ["garbage", "truncated", "wrong_shape", "nan", "other_key"])
def test_a_corrupt_entry_is_warned_about_and_recomputed(data, tmp_path, damage):
    cache = FeatureCache(tmp_path)
    reference = cached(data, cache)
    (entry,) = tmp_path.glob("*.pt")
    if damage == "garbage":
        entry.write_bytes(b"not a torch file")
    elif damage == "truncated":
        entry.write_bytes(entry.read_bytes()[:1000])
    else:
        payload = torch.load(entry, weights_only=True)
        if damage == "wrong_shape":
            payload["days"][0]["labels"] = payload["days"][0]["labels"][:-1]
        elif damage == "nan":
            payload["days"][1]["features"][0, 0] = float("nan")
        else:
            payload["key"] = "0" * 64
        torch.save(payload, entry)
    with pytest.warns(UserWarning, match="corrupt"):
        again = cached(data, cache)
    assert same(again, reference) and cache.stats.corrupt == 1 and cache.stats.misses == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert same(cached(data, cache), reference)  # stored again, whole


def test_the_folder_is_bounded_least_recently_used_first(data, tmp_path):
    cache = FeatureCache(tmp_path)
    chains = [SignalChain(**CHAIN, window_ms=w) for w in (100.0, 150.0, 200.0)]
    for chain in chains:
        cached(data, cache, chain)
    entries = sorted(tmp_path.glob("*.pt"), key=lambda p: p.stat().st_mtime_ns)
    size = entries[0].stat().st_size
    for age, path in enumerate(entries):  # distinct mtimes: 100 ms oldest
        os.utime(path, ns=(10**18 + age * 10**9, 10**18 + age * 10**9))
    cache.read(cache.key(fc._file_identity(data, "P01", {}), chains[0], data))  # a hit: now the newest
    cache.max_bytes = 2.5 * size
    removed = cache.evict()
    assert [p.name for p in removed] == [entries[1].name] and len(list(tmp_path.glob("*.pt"))) == 2
    cache.max_bytes = 0.5 * size
    cached(data, cache, SignalChain(**CHAIN, window_ms=120.0))
    assert len(list(tmp_path.glob("*.pt"))) == 1  # only the entry just written stays


def test_an_unwritable_folder_warns_once_and_the_run_goes_on(data, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the folder should be")
    cache = FeatureCache(blocker / "features")
    with pytest.warns(UserWarning, match="cannot store"):
        windows = cached(data, cache)
    assert same(windows, [SignalChain(**CHAIN).features(r) for r in data.load_subject("P01")]) and cache.stats.write_failed
    assert "could not be written" in cache.stats.line(cache.folder)


def test_parallel_writers_of_one_key_leave_one_whole_entry(data, tmp_path):
    first, second = FeatureCache(tmp_path), FeatureCache(tmp_path)
    a, b = subject_features(data, "P01", SignalChain(**CHAIN), first), subject_features(data, "P01", SignalChain(**CHAIN), second)
    assert same(a.windows(), b.windows())  # both missed, both stored: the last rename wins
    assert len(list(tmp_path.glob("*.pt"))) == 1 and not list(tmp_path.glob(".*.tmp"))


def test_config_keys_are_checked_and_the_default_folder_follows_the_data(compose, tmp_path):
    cfg = compose(["+scenario=days", f"dataset.cache_dir={tmp_path}"])
    assert build_study(cfg).feature_cache.folder == tmp_path / "features"
    assert build_study(compose(["+scenario=days", "cache.features=false"])).feature_cache is None
    assert build_study(compose(["+scenario=days", f"cache.dir={tmp_path}/f", "cache.max_gb=0.5"])).feature_cache.max_bytes == 0.5e9
    for override, key in (("cache.features=yes", "cache.features"), ("cache.max_gb=-1", "cache.max_gb"), ("cache.dir=''", "cache.dir")):
        with pytest.raises(ConfigError, match=key):
            build_study(compose(["+scenario=days", override]))
    cfg = compose(["+scenario=days", "dataset=folder", "dataset.root=/nowhere"])
    assert cache_from_config(cfg).folder.name == "features"


def test_a_study_through_the_cache_gives_the_rows_of_an_uncached_one(compose, tmp_path, capsys):
    def run(name: str, *extra: str):
        cfg = compose(["+scenario=days", *TINY, "logger=none", "progress=false", "checkpoints=false", f"dataset.cache_dir={tmp_path / 'data'}", *extra])
        build_study(cfg).run(tmp_path / name)
        return (tmp_path / name / "results.csv").read_text(), capsys.readouterr().out

    plain, out = run("off", "cache.features=false")
    assert "feature cache: off" in out
    cold, out = run("cold")
    assert "0 recording(s) read from the cache, 3 filtered" in out
    warm, out = run("warm")
    assert "3 recording(s) read from the cache, 0 filtered" in out
    assert plain == cold == warm
    resumed, out = run("cold", "cache.features=false")  # the cache settings are not results: the folder accepts the run
    assert resumed == cold


WARM_RUN = """
import sys
from hydra import compose, initialize_config_dir
from deltacl.app import config_dir
from deltacl.scenarios.study import build_study
with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
    cfg = compose(config_name="config", overrides=sys.argv[2:])
build_study(cfg).run(sys.argv[1], verbose=False)
print(sorted(m for m in ("scipy.signal", "torchmetrics") if m in sys.modules))
"""


def test_a_warm_run_imports_neither_scipy_signal_nor_torchmetrics(compose, tmp_path):
    import subprocess
    import sys

    overrides = ["+scenario=days", *TINY, "logger=none", "progress=false", "checkpoints=false", f"dataset.cache_dir={tmp_path / 'data'}"]
    build_study(compose(overrides)).run(tmp_path / "cold", verbose=False)  # fills the cache
    out = subprocess.run([sys.executable, "-c", WARM_RUN, str(tmp_path / "warm"), *overrides], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"  # the filter design and the torchmetrics Metric are imported only when used
