"""The generated files on disk: written once into a folder per config, complete when the manifest is.

:func:`write_dataset` writes every day in the DELTA layout (keeping readable files already
there) and ``manifest.json`` last and atomically; :func:`is_complete` says whether a folder
holds exactly a config's data; :func:`default_cache_dir` is ``$DELTACL_CACHE`` or
``~/.cache/deltacl``.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from deltacl.data.delta import delta_path, write_delta_file
from deltacl.data.synthetic.config import GENERATOR_VERSION, SyntheticConfig, lsb_uv
from deltacl.data.synthetic.emg import generate_day

MANIFEST = "manifest.json"


def _file_ok(path: Path, cfg: SyntheticConfig) -> bool:
    """Whether ``path`` holds a readable dataset of the expected name and shape."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            node = f.get(path.stem)
            return isinstance(node, h5py.Dataset) and node.shape == (cfg.n_samples, cfg.n_channels + 1)
    except OSError:
        return False


def _manifest(cfg: SyntheticConfig) -> dict[str, Any]:
    return {**cfg.to_dict(), "generator_version": GENERATOR_VERSION, "lsb_uv": lsb_uv(cfg)}


def _write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")  # unique: safe with concurrent writers
    try:
        os.fchmod(fd, 0o644)  # mkstemp makes it owner-only; the cache may be shared
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=2, sort_keys=True)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_dataset(root: str | os.PathLike, cfg: SyntheticConfig) -> Path:
    """Write every subject and day of ``cfg`` into ``root`` in the DELTA layout.

    Subjects 1..n_subjects, days 0..n_days-1. Files already present (readable, right shape)
    are kept; ``manifest.json`` (the config as a dict, plus ``generator_version`` and
    ``lsb_uv``) is written last and atomically, so its presence means the set is complete.

    Returns:
        ``root`` as a Path.

    Example:
        >>> import tempfile
        >>> cfg = SyntheticConfig(n_days=1, fs=1000.0, repetition_s=0.25, n_repetitions=1)
        >>> tmp = tempfile.TemporaryDirectory()
        >>> root = write_dataset(tmp.name, cfg)
        >>> sorted(p.name for p in root.rglob("*") if p.is_file())
        ['P01_00.h5', 'manifest.json']
        >>> tmp.cleanup()
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    for subject in range(1, cfg.n_subjects + 1):
        for day in range(cfg.n_days):
            path = delta_path(root, subject, day)
            if not (path.is_file() and _file_ok(path, cfg)):
                write_delta_file(path, generate_day(cfg, subject, day))
    _write_json_atomic(root / MANIFEST, _manifest(cfg))
    return root


def default_cache_dir() -> Path:
    """``$DELTACL_CACHE`` if set, else ``~/.cache/deltacl``."""
    env = os.environ.get("DELTACL_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "deltacl"


def is_complete(root: str | os.PathLike, cfg: SyntheticConfig) -> bool:
    """Whether ``root`` holds a finished dataset of exactly ``cfg`` (manifest matches, files exist)."""
    root = Path(root)
    try:
        manifest = json.loads((root / MANIFEST).read_text())
    except (OSError, ValueError):
        return False
    if manifest != _manifest(cfg):
        return False
    return all(delta_path(root, s, d).is_file() for s in range(1, cfg.n_subjects + 1) for d in range(cfg.n_days))

