"""Tests of the synthetic DELTA-like generator (deltacl.data.synthetic).

Small configs (1 kHz, 0.5 s repetitions, 4 repetitions, 4 days) keep the file fast; one
DELTA-size call checks the real shape.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from deltacl.data import synthetic
from deltacl.data.delta import DELTA_CLASSES, DeltaDataset, delta_path, read_delta_matrix
from deltacl.data.synthetic import (
    MANIFEST,
    SyntheticConfig,
    SyntheticDelta,
    class_names,
    generate_day,
    is_complete,
    lsb_uv,
    write_dataset,
)
from deltacl.errors import ConfigError

SMALL = dict(fs=1000.0, repetition_s=0.5, n_repetitions=4, n_days=4)


def small(**overrides: object) -> SyntheticConfig:
    return SyntheticConfig(**{**SMALL, **overrides})


@lru_cache(maxsize=None)
def day(cfg: SyntheticConfig, subject: int, d: int) -> np.ndarray:
    """Cached generate_day (configs are frozen, hence hashable); do not mutate the result."""
    out = generate_day(cfg, subject, d)
    out.flags.writeable = False
    return out


def bandpass(x: np.ndarray, fs: float, axis: int = 0) -> np.ndarray:
    """Zero-phase 4th-order Butterworth 20-450 Hz along ``axis``."""
    sos = signal.butter(4, [20.0, 450.0], "bandpass", fs=fs, output="sos")
    return signal.sosfiltfilt(sos, x.astype(np.float64), axis=axis)


def rep_rms(cfg: SyntheticConfig, matrix: np.ndarray) -> np.ndarray:
    """Per-repetition, per-channel RMS after band-pass: ``(classes, repetitions, channels)``.

    Each repetition is filtered on its own, as the paper does offline.
    """
    c, r, n_len = cfg.n_classes, cfg.n_repetitions, cfg.repetition_samples
    x = matrix[:, : cfg.n_channels].reshape(c, r, n_len, cfg.n_channels)
    return np.sqrt(np.mean(bandpass(x, cfg.fs, axis=2) ** 2, axis=2))


def corr(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1])


# --------------------------------------------------------------------------- layout


def test_shape_dtype_and_label_blocks() -> None:
    cfg = small()
    m = day(cfg, 1, 0)
    n_len = cfg.repetition_samples
    assert n_len == 500
    assert m.shape == (cfg.n_classes * cfg.n_repetitions * n_len, 65) == (cfg.n_samples, cfg.n_channels + 1)
    assert m.dtype == np.float32
    expected = np.repeat(np.arange(cfg.n_classes), cfg.n_repetitions * n_len)
    np.testing.assert_array_equal(m[:, -1], expected)
    assert np.isfinite(m).all()


def test_delta_size_shape() -> None:
    m = generate_day(SyntheticConfig(), 1, 0)
    assert m.shape == (280_000, 65)
    assert m.dtype == np.float32
    np.testing.assert_array_equal(np.bincount(m[:, -1].astype(int)), [40_000] * 7)


@settings(max_examples=8, deadline=None)
@given(
    rows=st.integers(2, 6),
    cols=st.integers(1, 5),
    n_classes=st.integers(2, 9),
    reps=st.integers(1, 3),
    n_len=st.integers(1, 60),
)
def test_layout_for_any_small_config(rows: int, cols: int, n_classes: int, reps: int, n_len: int) -> None:
    cfg = SyntheticConfig(grid=(rows, cols), n_classes=n_classes, n_repetitions=reps, fs=1000.0, repetition_s=n_len / 1000.0, n_days=1)
    m = generate_day(cfg, 1, 0)
    assert m.shape == (n_classes * reps * n_len, rows * cols + 1)
    np.testing.assert_array_equal(m[:, -1], np.repeat(np.arange(n_classes), reps * n_len))


def test_write_dataset_layout_and_round_trip(tmp_path: Path) -> None:
    cfg = small(n_subjects=2, n_days=2)
    root = write_dataset(tmp_path, cfg)
    assert root == tmp_path
    files = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file())
    assert files == ["P01/0/P01_00.h5", "P01/1/P01_01.h5", "P02/0/P02_00.h5", "P02/1/P02_01.h5", MANIFEST]
    manifest = json.loads((tmp_path / MANIFEST).read_text())
    assert {k: manifest[k] for k in cfg.to_dict()} == cfg.to_dict()
    assert manifest["lsb_uv"] == lsb_uv(cfg)

    ds = DeltaDataset(tmp_path, n_channels=64, n_repetitions=cfg.n_repetitions, fs=cfg.fs, powerline=cfg.powerline, class_names=DELTA_CLASSES)
    assert ds.subjects() == ["P01", "P02"]
    recs = ds.load_subject("P02")
    assert [r.day for r in recs] == [0, 1]
    rec = recs[1]
    assert rec.fs == 1000.0 and rec.powerline == 50.0 and rec.class_names == DELTA_CLASSES
    n_len = cfg.repetition_samples
    np.testing.assert_array_equal(rec.labels.numpy(), np.repeat(np.arange(7), 4 * n_len))
    np.testing.assert_array_equal(rec.repetitions.numpy(), np.tile(np.repeat(np.arange(4), n_len), 7))
    assert [(s.label, s.repetition, s.length) for s in rec.segments()[:5]] == [(0, 0, 500), (0, 1, 500), (0, 2, 500), (0, 3, 500), (1, 0, 500)]
    np.testing.assert_array_equal(rec.emg.numpy(), day(cfg, 2, 1)[:, :64])


def test_class_names() -> None:
    assert class_names(7) == DELTA_CLASSES
    assert class_names(3) == DELTA_CLASSES[:3]
    assert class_names(9) == DELTA_CLASSES + ("gesture_7", "gesture_8")


def test_config_validation() -> None:
    with pytest.raises(ConfigError, match="powerline"):
        SyntheticConfig(fs=1000.0, powerline=500.0)
    with pytest.raises(ConfigError, match="fs"):
        SyntheticConfig(fs=250.0)
    with pytest.raises(ConfigError, match="n_classes"):
        SyntheticConfig(n_classes=1)
    with pytest.raises(ValueError, match="day"):
        generate_day(small(), 1, 4)  # days are 0..3
    with pytest.raises(ValueError, match="subject"):
        generate_day(small(), 2, 0)
    # YAML gives lists: they become tuples, so equal configs hash (and cache) equally.
    assert SyntheticConfig(grid=[8, 8]) == SyntheticConfig()
    assert SyntheticConfig(grid=[8, 8]).digest() == SyntheticConfig().digest()


# --------------------------------------------------------------------------- determinism


def test_same_config_gives_identical_data() -> None:
    cfg = small()
    np.testing.assert_array_equal(generate_day(cfg, 1, 2), generate_day(small(), 1, 2))


def test_one_day_alone_equals_that_day_of_a_full_run(tmp_path: Path) -> None:
    cfg = small(n_subjects=2, n_days=3)
    write_dataset(tmp_path, cfg)
    from_file = read_delta_matrix(delta_path(tmp_path, 2, 2), 64)
    np.testing.assert_array_equal(from_file, generate_day(cfg, 2, 2))
    # n_days / n_subjects only say which files exist; they do not change a day's data.
    np.testing.assert_array_equal(generate_day(small(n_days=6, n_subjects=3), 2, 2), from_file)


def test_seed_subject_and_day_change_the_data() -> None:
    base = day(small(), 1, 1)[:, :64]
    assert not np.array_equal(base, day(small(seed=1), 1, 1)[:, :64])
    assert not np.array_equal(base, day(small(n_subjects=2), 2, 1)[:, :64])
    assert not np.array_equal(base, day(small(), 1, 2)[:, :64])


# --------------------------------------------------------------------------- ADC


def test_values_are_whole_lsbs_inside_the_adc_range() -> None:
    cfg = small()
    lsb = lsb_uv(cfg)
    assert lsb == 2 * 16384.0 / 2**16 == 0.5
    for d in range(cfg.n_days):
        codes = day(cfg, 1, d)[:, :64].astype(np.float64) / lsb
        np.testing.assert_array_equal(codes, np.round(codes))
        assert codes.min() > -(2**15) and codes.max() < 2**15 - 1
        assert np.abs(codes).max() < 0.5 * 2**15  # wide headroom: clipping is not close


def test_a_too_small_adc_range_raises_instead_of_clipping() -> None:
    with pytest.raises(ConfigError, match="adc_range_uv"):
        generate_day(small(adc_range_uv=200.0), 1, 0)


# --------------------------------------------------------------------------- plausibility


def test_gestures_are_far_above_rest_after_bandpass() -> None:
    cfg = small()
    rms = rep_rms(cfg, day(cfg, 1, 0))  # (c, r, 64)
    rest = rms[0].mean(0)
    gesture = rms[1:].mean((0, 1))
    assert np.median(gesture / rest) > 3.0
    # Tens to a few hundred uV during gestures, a few uV at rest.
    assert 10.0 < np.median(rms[1:]) < 200.0
    assert 50.0 < rms[1:].max() < 1000.0
    assert np.median(rest) < 15.0


def test_powerline_peak_and_emg_band_in_the_spectrum() -> None:
    cfg = small()
    m = day(cfg, 1, 0)
    block = cfg.n_repetitions * cfg.repetition_samples
    f, p = signal.welch(m[:block, :64].astype(np.float64), fs=cfg.fs, nperseg=1000, axis=0)  # rest, 1 Hz bins
    hum = p[f == cfg.powerline][0]
    around = np.median(p[((f > 30) & (f < 45)) | ((f > 55) & (f < 70))], axis=0)
    assert np.median(hum / around) > 10.0
    # Hand closing after band-pass: the EMG spectrum peaks near 100 Hz (60-200 Hz, hum bin excluded).
    y = bandpass(m[block : 2 * block, :64], cfg.fs)
    f, p = signal.welch(y, fs=cfg.fs, nperseg=500, axis=0)
    p[np.abs(f - cfg.powerline) < 5] = 0.0
    peak = f[np.argmax(p.mean(1))]
    assert 60.0 <= peak <= 200.0


def test_neighbouring_channels_are_more_correlated_than_distant_ones() -> None:
    cfg = small()
    block = cfg.n_repetitions * cfg.repetition_samples
    x = day(cfg, 1, 0)[block : 2 * block, :64].astype(np.float64)  # hand closing
    for f0 in (cfg.powerline, 3 * cfg.powerline):  # hum is common to all channels: notch it out
        b, a = signal.iirnotch(f0, 30.0, fs=cfg.fs)
        x = signal.filtfilt(b, a, x, axis=0)
    c = np.corrcoef(bandpass(x, cfg.fs).T)
    # channel = row * 8 + col; rows go around the forearm, so row r + 4 is the far side
    along = np.mean([c[r * 8 + k, r * 8 + k + 1] for r in range(8) for k in range(7)])
    around = np.mean([c[r * 8 + k, ((r + 1) % 8) * 8 + k] for r in range(8) for k in range(8)])
    far = np.mean([abs(c[r * 8 + k, ((r + 4) % 8) * 8 + k]) for r in range(8) for k in range(8)])
    assert along > 0.7 and around > 0.7
    assert far < min(along, around) - 0.2


def test_faulty_channels_appear_only_on_shifted_days() -> None:
    """fault_probability=1 (with shift=1): every shifted day has one dead and one noisy channel."""
    cfg = small(fault_probability=1.0)
    block = cfg.n_repetitions * cfg.repetition_samples
    for d in (1, 2):
        m = day(cfg, 1, d)
        raw_sd = m[:, :64].std(0)
        assert np.sum(raw_sd < 2.0) == 1  # dead: flat, a few LSB
        alive = raw_sd >= 2.0
        rest = np.sqrt(np.mean(bandpass(m[:block, :64], cfg.fs) ** 2, axis=0))[alive]
        assert np.sum(rest > 4 * np.median(rest)) == 1  # noisy: high broadband noise
    assert np.all(day(cfg, 1, 0)[:, :64].std(0) > 2.0)  # day 0 is the reference: no fault
    assert np.all(day(small(fault_probability=1.0, shift=0.0), 1, 1)[:, :64].std(0) > 2.0)


# --------------------------------------------------------------------------- day-to-day shift


def class_patterns(cfg: SyntheticConfig, d: int) -> np.ndarray:
    """``(classes, repetitions, 64)`` per-repetition RMS of day ``d`` (subject 1)."""
    return rep_rms(cfg, day(cfg, 1, d))


def within_and_cross_correlation(cfg: SyntheticConfig) -> tuple[float, list[float]]:
    """Correlation of each class's mean 64-channel RMS pattern, averaged over classes.

    within: day 0 repetitions 0-1 vs day 0 repetitions 2-3; cross (one per day k >= 1): day 0
    repetitions 0-1 vs day k repetitions 2-3 (same number of repetitions on both sides).
    """
    h = cfg.n_repetitions // 2
    f0 = class_patterns(cfg, 0)
    within = float(np.mean([corr(f0[c, :h].mean(0), f0[c, h:].mean(0)) for c in range(cfg.n_classes)]))
    cross = []
    for k in range(1, cfg.n_days):
        fk = class_patterns(cfg, k)
        cross.append(float(np.mean([corr(f0[c, :h].mean(0), fk[c, h:].mean(0)) for c in range(cfg.n_classes)])))
    return within, cross


def test_shift_lowers_cross_day_pattern_correlation() -> None:
    within, cross = within_and_cross_correlation(small())
    assert within > 0.98
    assert all(c < within - 0.05 for c in cross), (within, cross)


def test_no_shift_keeps_cross_day_correlation_at_the_within_day_level() -> None:
    within, cross = within_and_cross_correlation(small(shift=0.0))
    assert all(c > within - 0.03 for c in cross), (within, cross)


def test_day_zero_does_not_depend_on_shift() -> None:
    np.testing.assert_array_equal(day(small(), 1, 0), day(small(shift=0.0), 1, 0))


def nearest_class_mean_accuracy(train: np.ndarray, test: np.ndarray) -> float:
    """Balanced accuracy of a nearest-class-mean classifier.

    train, test: ``(classes, repetitions, 64)`` feature vectors grouped by class.
    """
    means = train.mean(1)  # (c, 64)
    d = ((test[:, :, None, :] - means[None, None]) ** 2).sum(-1)  # (c, r, c)
    return float((d.argmin(-1) == np.arange(len(means))[:, None]).mean())


def test_a_day_zero_classifier_degrades_on_shifted_days() -> None:
    """Checks the direction (shift hurts a batch model; no shift does not), not a tuned number.

    Nearest class mean on per-repetition RMS, trained on day 0 repetitions 0-1, tested on day 0
    repetitions 2-3 (within) and on repetitions 2-3 of days 1-3 (cross). The random draws do
    not depend on ``shift``, so shift=1 vs shift=0 is a paired comparison: same noise, same
    subject, only the day-to-day shift differs. The tolerances cover the sampling noise of
    2 training repetitions.
    """
    h = SMALL["n_repetitions"] // 2
    cross = {}
    for shift in (1.0, 0.0):
        cfg = small(shift=shift)
        f0 = class_patterns(cfg, 0)
        within = nearest_class_mean_accuracy(f0[:, :h], f0[:, h:])  # day 0 is the same for both shifts
        cross[shift] = float(np.mean([nearest_class_mean_accuracy(f0[:, :h], class_patterns(cfg, k)[:, h:]) for k in range(1, cfg.n_days)]))
    assert within >= 0.9, (within, cross)
    assert cross[0.0] >= within - 0.1, (within, cross)  # no shift: no systematic loss
    assert cross[1.0] <= cross[0.0] - 0.1, (within, cross)  # shift: clearly worse
    assert cross[1.0] <= within - 0.15, (within, cross)


# --------------------------------------------------------------------------- cache


def mtimes(root: Path) -> dict[str, tuple[int, int]]:
    """``relative path -> (mtime_ns, inode)`` of every file (an atomic rewrite changes the inode)."""
    return {p.relative_to(root).as_posix(): (p.stat().st_mtime_ns, p.stat().st_ino) for p in root.rglob("*") if p.is_file()}


CACHE = dict(fs=1000.0, repetition_s=0.25, n_repetitions=2, n_days=2)


def test_synthetic_delta_generates_once_then_reuses(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ds = SyntheticDelta(cache_dir=tmp_path, **CACHE)
    assert ds.root.parent == tmp_path
    assert ds.root.name.startswith("synthetic-") and len(ds.root.name) == len("synthetic-") + 12
    int(ds.root.name[-12:], 16)  # hex
    assert ds.subjects() == ["P01"]
    assert ds.fs == 1000.0 and ds.powerline == 50.0 and ds.n_channels == 64 and ds.class_names == DELTA_CLASSES
    recs = ds.load_subject("P01")
    assert [r.day for r in recs] == [0, 1]
    assert recs[0].repetitions_of(3) == [0, 1]
    before = mtimes(ds.root)
    assert set(before) == {"P01/0/P01_00.h5", "P01/1/P01_01.h5", MANIFEST}

    def no_generation(*args: object) -> None:
        raise AssertionError("a complete cache must not be regenerated")

    monkeypatch.setattr(synthetic, "generate_day", no_generation)
    again = SyntheticDelta(cache_dir=tmp_path, **CACHE)
    assert again.root == ds.root
    assert len(again.load_subject("P01")) == 2
    assert mtimes(ds.root) == before  # nothing written
    # Another config gets another folder.
    monkeypatch.undo()
    other = SyntheticDelta(cache_dir=tmp_path, **{**CACHE, "seed": 1})
    assert other.root != ds.root and other.root.parent == tmp_path


def test_missing_manifest_or_file_triggers_regeneration(tmp_path: Path) -> None:
    ds = SyntheticDelta(cache_dir=tmp_path, **CACHE)
    cfg = ds.config
    day1 = delta_path(ds.root, 1, 1)
    original = read_delta_matrix(day1, 64)
    before = mtimes(ds.root)

    # A run killed after day 0: day 1 and the manifest are missing.
    day1.unlink()
    (ds.root / MANIFEST).unlink()
    assert not is_complete(ds.root, cfg)
    SyntheticDelta(cache_dir=tmp_path, **CACHE)
    assert is_complete(ds.root, cfg)
    np.testing.assert_array_equal(read_delta_matrix(day1, 64), original)
    after = mtimes(ds.root)
    assert after["P01/0/P01_00.h5"] == before["P01/0/P01_00.h5"]  # complete files are kept

    # A half-written manifest is not trusted either.
    (ds.root / MANIFEST).write_text('{"n_subjects": 1, ')
    assert not is_complete(ds.root, cfg)
    SyntheticDelta(cache_dir=tmp_path, **CACHE)
    assert json.loads((ds.root / MANIFEST).read_text())["seed"] == 0
    assert is_complete(ds.root, cfg)


def test_cache_dir_defaults_to_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DELTACL_CACHE", str(tmp_path))
    ds = SyntheticDelta(**{**CACHE, "n_days": 1})
    assert ds.root.parent == tmp_path
    assert (ds.root / MANIFEST).is_file()


def test_unknown_field_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="n_dayz"):
        SyntheticDelta(cache_dir=tmp_path, n_dayz=3)
