"""The feature cache: each subject's filtered RMS windows (before normalization), kept on disk.

Filtering is the slowest step a run repeats (a DELTA-size day, 280,000 x 64 at 2 kHz, is a
second or more of zero-phase filtering); the windows only change when the recordings, the way
they are read, or the signal chain change. So :func:`subject_features` stores every day of a
subject as one entry ``<cache dir>/<key>.pt`` and reads it back on the next run.

**The key** (sha256 of the parts, in the entry too) is everything that changes the windows:

* the recordings. For a data set with ``day_files(subject)`` (synthetic, DELTA, folder) each
  file's *size, mtime (ns) and three 64 KiB content samples* (start, middle, end), taken
  before anything is read, so a hit skips reading the raw EMG (~0.4 s a DELTA day); plus the
  data set's config (``dataset.*`` resolved: fs, powerline, channels, repetitions, selection
  of subjects / days) and the subject. Risk: an edit that keeps the size *and* the mtime and
  touches no sampled block is missed; ordinary writes (a regenerated or edited file, a copy
  without ``cp -p``) change the mtime, so they miss (recomputed), never hit wrongly. For a
  data set without ``day_files`` (flexemg) the loaded recordings themselves: a hash of every
  EMG byte, the labels, repetitions, run starts, fs and mains (no risk, but the raw EMG is read).
* the chain's :meth:`~deltacl.signal.chain.SignalChain.describe` (filters, mode, window, hop,
  rounding; the rate comes with the data set or the file content) and its class;
* the deltacl version, :data:`FORMAT_VERSION` and a digest of the source of ``deltacl/data``
  and ``deltacl/signal`` (and of the data set's own module), so changed loading or filtering
  code never reads windows of the old code.

**Entries** are plain tensors, strings and numbers (read with ``torch.load(weights_only=True)``),
written once with an atomic rename (:func:`~deltacl.scenarios.run_folder.atomic_torch_save`):
parallel jobs of a sweep that miss the same subject both compute it and the last rename wins
with identical content; a reader sees a whole entry or none. An unreadable or inconsistent
entry is warned about, removed and recomputed. A cache folder that cannot be written is warned
about once and the run goes on uncached. The folder is bounded: after a write, entries are
removed oldest first (by last use: a hit touches the entry) until it holds ``max_gb``.

Example:
    >>> import tempfile
    >>> from deltacl.data.synthetic import SyntheticDelta
    >>> from deltacl.signal.chain import SignalChain
    >>> tmp = tempfile.mkdtemp()
    >>> data = SyntheticDelta(tmp, n_days=2, fs=1000.0, repetition_s=0.5, n_repetitions=2)
    >>> cache = FeatureCache(Path(tmp) / "features", dataset_config={"n_days": 2})
    >>> chain = SignalChain(band_high=450.0)
    >>> days = subject_features(data, "P01", chain, cache).windows()  # filtered and stored
    >>> again = subject_features(data, "P01", chain, cache)  # read back: no raw EMG read
    >>> cache.stats.hits, cache.stats.misses, torch.equal(days[1].features, again.windows()[1].features)
    (1, 1, True)
    >>> again.infos[1].day, again.infos[1].fs, days[0].features.shape
    (1, 1000.0, torch.Size([98, 64]))
    >>> _ = subject_features(data, "P01", SignalChain(band_high=450.0, window_ms=100.0), cache).windows()
    >>> cache.stats.misses  # another window: another key
    2
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import sys
import time
import warnings
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import torch

import deltacl
from deltacl.data.recording import Recording
from deltacl.errors import ConfigError, DeltaclError
from deltacl.signal.chain import SignalChain, WindowFeatures

#: Version of the entry layout; part of the key, so a new layout never reads an old entry.
FORMAT_VERSION = 1
#: bytes of each content sample of a recording file (start, middle, end)
SAMPLE_BYTES = 1 << 16
SUFFIX = ".pt"


@dataclass(frozen=True)
class RecordingInfo:
    """What the runner reads of a recording besides its windows (kept in the entry, so a hit
    needs no raw EMG). ``n_classes`` as :class:`~deltacl.data.recording.Recording`."""

    subject: str
    day: int
    fs: float
    powerline: float | None
    n_channels: int
    class_names: tuple[str, ...]
    source: str

    @property
    def n_classes(self) -> int:
        return len(self.class_names)

    @classmethod
    def of(cls, rec: Recording) -> "RecordingInfo":
        return cls(rec.subject, rec.day, float(rec.fs), None if rec.powerline is None else float(rec.powerline), rec.n_channels, tuple(rec.class_names), rec.source)


@dataclass
class CacheStats:
    """Subjects read from the cache (``hits``) or computed (``misses``), and their days."""

    hits: int = 0
    misses: int = 0
    days_read: int = 0
    days_computed: int = 0
    corrupt: int = 0
    write_failed: bool = False
    read_s: float = 0.0  # wall time spent looking entries up and reading them
    filter_s: float = 0.0  # wall time spent computing the windows of missed subjects

    def line(self, folder: Path | None) -> str:
        """One line for the end of a run."""
        if folder is None:
            return "feature cache: off (cache.features=false): every recording was filtered"
        if self.hits + self.misses == 0:
            return f"feature cache ({folder}): not used (no subject left to compute)"
        text = f"feature cache ({folder}): {self.days_read} recording(s) read from the cache, {self.days_computed} filtered"
        text += f" ({self.hits} subject(s) hit, {self.misses} missed; {self.read_s:.2f} s reading, {self.filter_s:.2f} s filtering)"
        if self.corrupt:
            text += f"; {self.corrupt} corrupt entr{'y' if self.corrupt == 1 else 'ies'} recomputed"
        if self.write_failed:
            text += "; the folder could not be written (nothing stored)"
        return text


class FeatureCache:
    """Entries ``<folder>/<key>.pt``; ``dataset_config`` is the resolved ``dataset`` node (part of
    file-based keys); at most ``max_bytes`` on disk (oldest removed first)."""

    def __init__(self, folder: str | os.PathLike, dataset_config: dict | None = None, max_bytes: float = 5e9) -> None:
        self.folder = Path(folder)
        self.dataset_config = dataset_config or {}
        self.max_bytes = float(max_bytes)
        self.stats = CacheStats()

    def key(self, recordings: dict, chain: SignalChain, dataset: object) -> str:
        """sha256 (hex) of the recordings' identity, the chain and the code (see the module docstring)."""
        parts = {
            "format": FORMAT_VERSION,
            "deltacl": deltacl.__version__,
            "code": code_digest(_module_file(type(dataset))),
            "chain": [type(chain).__module__, type(chain).__qualname__, chain.describe()],
            "recordings": recordings,
        }
        return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()

    def path(self, key: str) -> Path:
        return self.folder / f"{key}{SUFFIX}"

    def read(self, key: str) -> tuple[list[WindowFeatures], list[RecordingInfo]] | None:
        """The entry of ``key``, or ``None`` (absent, or corrupt: warned about and removed)."""
        from deltacl.tensorfile import load_tensors

        path = self.path(key)
        if not path.is_file():
            return None
        try:
            entry = unpack(load_tensors(path, "a deltacl feature-cache entry"), key)
        except (DeltaclError, KeyError, TypeError, ValueError) as exc:
            self.stats.corrupt += 1
            warnings.warn(f"feature cache: {path} is corrupt ({exc}); removed, filtering again", stacklevel=3)
            with contextlib.suppress(OSError):
                path.unlink()
            return None
        with contextlib.suppress(OSError):
            os.utime(path)  # last use: eviction removes the least recently used first
        return entry

    def write(self, key: str, days: list[WindowFeatures], infos: list[RecordingInfo]) -> None:
        """Store an entry (atomic rename), then evict; a failure warns once and stores nothing."""
        from deltacl.scenarios.run_folder import RunFolderError, atomic_torch_save

        if self.stats.write_failed:
            return
        try:
            atomic_torch_save(pack(key, days, infos), self.path(key))
        except RunFolderError as exc:
            self.stats.write_failed = True
            warnings.warn(f"feature cache: cannot store entries ({exc}); this run goes on without storing", stacklevel=3)
            return
        self.evict(keep=self.path(key))

    def evict(self, keep: Path | None = None) -> list[Path]:
        """Remove entries, least recently used first, until the folder holds at most ``max_bytes``
        (never ``keep``, the entry just written); also temp files of dead writers. Returns the removed."""
        from deltacl.scenarios.run_folder import remove_stale_temps

        remove_stale_temps(self.folder)
        entries = []
        for path in self.folder.glob(f"*{SUFFIX}"):
            with contextlib.suppress(OSError):  # another job may have removed it meanwhile
                st = path.stat()
                entries.append((st.st_mtime_ns, st.st_size, path))
        total = sum(size for _, size, _ in entries)
        removed = []
        for _, size, path in sorted(entries):
            if total <= self.max_bytes:
                break
            if path == keep:
                continue
            with contextlib.suppress(OSError):
                path.unlink()
                removed.append(path)
            total -= size
        return removed


class SubjectDays:
    """One subject's days: ``infos`` at once, :meth:`windows` computed (and stored) on first call.

    A resumed run whose units of this subject are all done asks only ``infos`` and filters nothing.
    ``workers``: recordings filtered at a time (:meth:`SignalChain.features_of`).
    """

    def __init__(self, infos: list[RecordingInfo], windows: list[WindowFeatures] | None = None, recordings: list[Recording] | None = None,
                 chain: SignalChain | None = None, store: Any = None, workers: int = 1) -> None:
        self.infos, self._windows, self._recordings, self._chain, self._store = infos, windows, recordings, chain, store
        self._workers = workers

    def windows(self) -> list[WindowFeatures]:
        """``(n_d, channels)`` float64 windows of every day (:meth:`SignalChain.features`)."""
        if self._windows is None:
            started = time.perf_counter()
            self._windows = self._chain.features_of(self._recordings, self._workers)
            self._recordings = None  # the raw EMG is no longer needed
            if self._store is not None:
                self._store(self._windows, self.infos, time.perf_counter() - started)
        return self._windows


def subject_features(dataset: Any, subject: str, chain: SignalChain, cache: FeatureCache | None, workers: int = 1) -> SubjectDays:
    """The days of ``subject``: from ``cache`` (no raw EMG read for a data set with ``day_files``)
    or loaded, their windows computed when asked (``workers`` recordings at a time) and then stored.

    ``cache=None``: load, compute when asked, store nothing. Without ``day_files`` on the data
    set, the key is the loaded recordings' content (see the module docstring).
    """
    if cache is None:
        recordings = dataset.load_subject(subject)
        return SubjectDays([RecordingInfo.of(r) for r in recordings], recordings=recordings, chain=chain, workers=workers)
    started = time.perf_counter()
    before = _file_identity(dataset, subject, cache.dataset_config)
    if before is not None:
        key = cache.key(before, chain, dataset)
    hit = cache.read(key) if before is not None else None
    if hit is not None:
        return _count_hit(cache, hit, started)
    recordings = dataset.load_subject(subject)
    if before is None:
        started = time.perf_counter()
        key = cache.key({"content": [content_fingerprint(rec) for rec in recordings]}, chain, dataset)
        hit = cache.read(key)
        if hit is not None:
            return _count_hit(cache, hit, started)

    def store(windows: list[WindowFeatures], infos: list[RecordingInfo], seconds: float) -> None:
        cache.stats.misses += 1
        cache.stats.days_computed += len(windows)
        cache.stats.filter_s += seconds
        if before is None or _file_identity(dataset, subject, cache.dataset_config) == before:  # unchanged while read
            cache.write(key, windows, infos)

    return SubjectDays([RecordingInfo.of(r) for r in recordings], recordings=recordings, chain=chain, store=store, workers=workers)


def _count_hit(cache: FeatureCache, entry, started: float) -> SubjectDays:
    cache.stats.read_s += time.perf_counter() - started
    cache.stats.hits += 1
    cache.stats.days_read += len(entry[0])
    return SubjectDays(entry[1], windows=entry[0])


def _file_identity(dataset: Any, subject: str, dataset_config: dict) -> dict | None:
    """The file-based key part, or ``None`` when the data set lists no files (or cannot now:
    loading then raises the data set's own error)."""
    day_files = getattr(dataset, "day_files", None)
    if day_files is None:
        return None
    try:
        files = [file_fingerprint(p) for p in day_files(subject)]
    except (DeltaclError, OSError):
        return None
    return {"files": files, "dataset": dataset_config, "subject": subject}


def file_fingerprint(path: str | os.PathLike) -> list:
    """``[size, mtime_ns, sha256 of three SAMPLE_BYTES blocks]`` of a file (see the module docstring).

    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "day.h5"; _ = p.write_bytes(b"emg" * 10)
    >>> size, mtime, digest = file_fingerprint(p); size, len(digest)
    (30, 64)
    """
    st = os.stat(path)
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for offset in sorted({0, max(0, st.st_size // 2 - SAMPLE_BYTES // 2), max(0, st.st_size - SAMPLE_BYTES)}):
            f.seek(offset)
            digest.update(f.read(SAMPLE_BYTES))
    return [st.st_size, st.st_mtime_ns, digest.hexdigest()]


def content_fingerprint(rec: Recording) -> str:
    """blake2b of everything of a loaded recording the windows depend on (every EMG byte)."""
    digest = hashlib.blake2b(digest_size=32)
    digest.update(json.dumps([list(rec.emg.shape), str(rec.emg.dtype), rec.fs, rec.powerline, list(rec.run_starts), list(rec.class_names)]).encode())
    for tensor in (rec.emg, rec.labels, rec.repetitions):
        digest.update(tensor.contiguous().numpy().tobytes())
    return digest.hexdigest()


def _module_file(cls: type) -> str | None:
    module = sys.modules.get(cls.__module__)
    return getattr(module, "__file__", None)


@lru_cache(maxsize=8)
def code_digest(extra_file: str | None = None) -> str:
    """sha256 of the source of ``deltacl/data`` and ``deltacl/signal`` (and ``extra_file``)."""
    root = Path(deltacl.__file__).parent
    files = sorted([*root.joinpath("data").rglob("*.py"), *root.joinpath("signal").rglob("*.py")])
    if extra_file is not None and Path(extra_file).is_file():
        files.append(Path(extra_file))
    digest = hashlib.sha256()
    for path in files:
        digest.update(str(path.relative_to(root) if path.is_relative_to(root) else path.name).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def pack(key: str, days: list[WindowFeatures], infos: list[RecordingInfo]) -> dict:
    """The entry: plain tensors, strings and numbers (``torch.load(weights_only=True)`` reads it)."""
    return {
        "format": FORMAT_VERSION,
        "key": key,
        "days": [
            {"features": d.features, "labels": d.labels, "repetitions": d.repetitions, "subject": i.subject, "day": i.day,
             "fs": i.fs, "powerline": i.powerline, "n_channels": i.n_channels, "class_names": list(i.class_names), "source": i.source}
            for d, i in zip(days, infos)
        ],
    }


def unpack(entry: Any, key: str) -> tuple[list[WindowFeatures], list[RecordingInfo]]:
    """The days of an entry, every field checked (``ValueError`` names the first wrong one)."""
    if not isinstance(entry, dict) or entry.get("format") != FORMAT_VERSION or entry.get("key") != key:
        raise ValueError("not an entry of this format and key")
    if not isinstance(entry.get("days"), list) or not entry["days"]:
        raise ValueError("no days")
    days, infos = [], []
    for d in entry["days"]:
        x, y, r = d["features"], d["labels"], d["repetitions"]
        if not all(isinstance(t, torch.Tensor) for t in (x, y, r)):
            raise ValueError("features, labels and repetitions must be tensors")
        if x.dtype != torch.float64 or x.ndim != 2 or x.shape[1] != int(d["n_channels"]) or y.dtype != torch.int64 or r.dtype != torch.int64:
            raise ValueError(f"features {x.dtype} {tuple(x.shape)}, labels {y.dtype}, repetitions {r.dtype}")
        if y.shape != (x.shape[0],) or r.shape != (x.shape[0],) or not bool(torch.isfinite(x).all()):
            raise ValueError("labels / repetitions of another length than the features, or non-finite features")
        power = d["powerline"]
        info = RecordingInfo(str(d["subject"]), int(d["day"]), float(d["fs"]), None if power is None else float(power), int(d["n_channels"]), tuple(str(c) for c in d["class_names"]), str(d["source"]))
        days.append(WindowFeatures(x, y, r, info.subject, info.day, info.class_names, info.source))
        infos.append(info)
    return days, infos


def cache_from_config(cfg: Any) -> FeatureCache | None:
    """The ``cache.*`` settings checked (:func:`~deltacl.scenarios.study.build_study` calls it):
    ``None`` with ``cache.features=false``. ``cache.dir: null`` means ``<dataset.cache_dir>/features``
    when the data set config sets a ``cache_dir`` (the synthetic generator's folder), else
    ``$DELTACL_CACHE/features`` or ``~/.cache/deltacl/features``.

    >>> from omegaconf import OmegaConf
    >>> cfg = OmegaConf.create({"cache": {"features": True, "dir": "/tmp/f", "max_gb": 0}, "dataset": {}})
    >>> cache_from_config(cfg)
    Traceback (most recent call last):
    ...
    deltacl.errors.ConfigError: cache.max_gb: expected a size in GB > 0 (finite), got 0
    """
    from omegaconf import OmegaConf

    node = cfg.get("cache")
    if node is None:
        node = {}
    enabled = node.get("features", True)
    if not isinstance(enabled, bool):
        raise ConfigError("cache.features", "true or false", enabled)
    folder, max_gb = node.get("dir"), node.get("max_gb", 5.0)
    if folder is not None and (not isinstance(folder, str) or not folder.strip()):
        raise ConfigError("cache.dir", "a folder path, or null (the data set's cache folder)", folder)
    if isinstance(max_gb, bool) or not isinstance(max_gb, (int, float)) or not 0 < float(max_gb) < math.inf:
        raise ConfigError("cache.max_gb", "a size in GB > 0 (finite)", max_gb)
    if not enabled:
        return None
    if folder is None:
        from deltacl.data.synthetic.cache import default_cache_dir

        data_dir = cfg.dataset.get("cache_dir") if "cache_dir" in cfg.dataset else None
        folder = Path(data_dir) / "features" if data_dir else default_cache_dir() / "features"
    dataset = OmegaConf.to_container(cfg.dataset, resolve=True)
    return FeatureCache(Path(folder).expanduser(), dataset_config=dataset, max_bytes=float(max_gb) * 1e9)
