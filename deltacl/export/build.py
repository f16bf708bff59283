"""Build, save, verify and load the TorchScript controller from a run's checkpoint.

Example (from a run folder)::

    python -m deltacl.export outputs/2026-12-14/17-00-00 --out controller.pt

``save_controller`` writes ``controller.pt`` and, beside it, ``controller.pt.manifest.json``
(:func:`manifest`: the file's sha256 and size, the config hash, the deltacl and torch
versions, fs, channels, classes, window / hop, dtype, fault settings). A TorchScript file is
code (loading it may run the file's own ``__setstate__``), so :func:`load_controller` checks
the manifest *before* ``torch.jit.load``, and loads exactly the bytes it hashed. The manifest
detects a corrupted, truncated, swapped or edited controller; it is not a signature: whoever
can replace both files can replace both, so a controller must come from a trusted source.

Checkpoints are found, read and checked by :mod:`deltacl.scenarios.checkpoint`. Export warns
when the checkpoint's model was trained on statistics the device does not use: zero-phase
features (the controller filters causally) or a ``norm_source`` other than ``calibration``
(the device calibrates the min-max statistics from the day's calibration recording).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import warnings
from pathlib import Path

import torch

import deltacl
from deltacl.errors import ConfigError, DataFormatError
from deltacl.export.controller import DEFAULT_FAULT_LIMIT, DEFAULT_SAFE_GESTURE, Controller
from deltacl.export.settings import check_controller_settings
from deltacl.scenarios.checkpoint import find_checkpoint, fit_intercept_of, has_random_features, read_checkpoint  # noqa: F401 (find_checkpoint: imported from here by callers)
from deltacl.signal.chain import SignalChain

METADATA = "metadata.json"
MANIFEST_SUFFIX = ".manifest.json"
MANIFEST_FORMAT = "deltacl-controller-manifest/1"
#: Where the device's min-max statistics come from (:meth:`Controller.calibrate`).
DEVICE_NORM_SOURCE = "calibration"


def config_hash(run_dir: Path) -> str:
    config = run_dir / "config.yaml"
    return hashlib.sha256(config.read_bytes()).hexdigest()[:16] if config.is_file() else ""


def safe_label(safe_gesture: int | str, class_names: list[str]) -> int:
    """A label index from an index or a class name."""
    if isinstance(safe_gesture, str):
        if safe_gesture.isdigit():
            safe_gesture = int(safe_gesture)
        elif safe_gesture in class_names:
            return class_names.index(safe_gesture)
        else:
            raise ConfigError("export.safe_gesture", f"a label index or one of {class_names}", safe_gesture)
    if not 0 <= safe_gesture < len(class_names):
        raise ConfigError("export.safe_gesture", f"a label in [0, {len(class_names) - 1}] ({class_names})", safe_gesture)
    return safe_gesture


def controller_from_checkpoint(
    path: str | Path,
    n_vote: int = 5,
    dtype: torch.dtype = torch.float32,
    fault_limit: float = DEFAULT_FAULT_LIMIT,
    safe_gesture: int | str = DEFAULT_SAFE_GESTURE,
) -> Controller:
    """A :class:`Controller` holding the checkpoint's model, statistics and signal chain."""
    path = Path(path)
    dtype_name = str(dtype).replace("torch.", "")
    check_controller_settings(n_vote, dtype_name, fault_limit, safe_gesture)
    ckpt = read_checkpoint(path)
    state, chain_cfg = ckpt["state"], ckpt["chain"]
    if chain_cfg["filter_mode"] != "causal":
        warnings.warn(
            f"{path}: the model was trained on {chain_cfg['filter_mode']} features but the controller filters causally; "
            "train with preprocessing=causal for decisions that match the offline pipeline",
            stacklevel=2,
        )
    norm_source = ckpt.get("norm_source", "not recorded")
    if norm_source != DEVICE_NORM_SOURCE:
        warnings.warn(
            f"{path}: the model was trained with min-max statistics from {norm_source!r} (norm_source), but the device "
            f"calibrates them from the day's calibration recording (Controller.calibrate, norm_source={DEVICE_NORM_SOURCE!r}); "
            f"train with preprocessing.normalization={DEVICE_NORM_SOURCE} for decisions that match the offline pipeline",
            stacklevel=2,
        )
    try:
        chain = SignalChain.from_description({**chain_cfg, "filter_mode": "causal"})
    except (TypeError, IndexError, KeyError) as exc:
        raise DataFormatError(path, "chain", "the signal chain's settings as a run writes them", f"{chain_cfg} ({exc})") from None
    random_features = has_random_features(state)
    fs = float(ckpt["fs"])
    window, hop = chain.window_samples(fs)
    class_names = list(ckpt["class_names"])
    safe = safe_label(safe_gesture, class_names)
    try:
        return Controller(
            sos=chain.sos(fs, None if ckpt["powerline"] is None else float(ckpt["powerline"])),
            fs=fs,
            n_channels=int(ckpt["n_channels"]),
            window=window,
            hop=hop,
            norm_min=ckpt["norm_min"],
            norm_max=ckpt["norm_max"],
            omega=state["omega"] if random_features else None,
            phase=state["phase"] if random_features else None,
            factor=state["factor"],
            targets=state["targets"],
            classes=state["classes"],
            class_names=class_names,
            forgetting=float(state["forgetting"]),
            n_vote=n_vote,
            config_hash=config_hash(path.parent.parent),
            version=deltacl.__version__,
            dtype=dtype,
            fault_limit=float(fault_limit),
            safe_gesture=safe,
            fit_intercept=fit_intercept_of(path, state),
        )
    except ValueError as exc:  # settings that only the checkpoint makes impossible (e.g. window % hop)
        raise DataFormatError(path, "chain", "settings a streaming controller can run", str(exc)) from None


# -- saving, the manifest, verified loading -----------------------------------------------------
def metadata(controller: Controller, source: Path, export_format: str = "torchscript") -> dict:
    return {
        "export_format": export_format,
        "fs": controller.fs,
        "n_channels": controller.n_channels,
        "window": controller.window,
        "hop": controller.hop,
        "n_vote": controller.n_vote,
        "class_names": controller.class_names,
        "config_hash": controller.config_hash,
        "deltacl_version": controller.version,
        "torch_version": torch.__version__,
        "source": str(source),
        "dtype": str(controller.norm_min.dtype).replace("torch.", ""),
        "fault_limit": controller.fault_limit,
        "safe_gesture": controller.safe_gesture,
        "fit_intercept": controller.fit_intercept,
    }


def manifest_path(path: str | Path) -> Path:
    """``controller.pt`` -> ``controller.pt.manifest.json`` (same folder)."""
    path = Path(path)
    return path.with_name(path.name + MANIFEST_SUFFIX)


def manifest(controller: Controller, data: bytes, source: Path, export_format: str = "torchscript") -> dict:
    """What the manifest records: the file's sha256 and size, and the setup it was built for."""
    return {
        "format": MANIFEST_FORMAT,
        "file": None,  # filled in by save_controller (the name, not the folder: files move)
        "sha256": hashlib.sha256(data).hexdigest(),
        "size_bytes": len(data),
        **metadata(controller, source, export_format),
        "n_classes": len(controller.class_names),
    }


def save_controller(controller: Controller, out: str | Path, source: Path | None = None) -> Path:
    """Script and save ``out`` and its manifest (both written atomically, controller first)."""
    out = prepare_out_path(out)
    scripted = torch.jit.script(controller)
    buffer = io.BytesIO()
    torch.jit.save(scripted, buffer, _extra_files={METADATA: json.dumps(metadata(controller, source or out), indent=2)})
    data = buffer.getvalue()
    record = manifest(controller, data, source or out) | {"file": out.name}
    _atomic_write(out, data)
    _atomic_write(manifest_path(out), (json.dumps(record, indent=2, sort_keys=True) + "\n").encode())
    return out


def prepare_out_path(out: str | Path) -> Path:
    """``out`` as a path whose folder exists; a :class:`DataFormatError` naming ``out`` when it is
    a folder or lies under a file (not the temporary file's name or a bare ``File exists``)."""
    out = Path(out)
    if out.is_dir():
        raise DataFormatError(out, "--out", "a file path for the controller", "an existing folder")
    blocking = next((p for p in out.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise DataFormatError(out, "--out", "a path in a folder", f"{blocking} is a file")
    out.parent.mkdir(parents=True, exist_ok=True)
    return out


def _atomic_write(path: Path, data: bytes) -> None:
    """Write ``path`` through a pid temp file and a rename (see :func:`prepare_out_path`)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def read_manifest(path: Path) -> dict:
    """The manifest beside ``path``, checked for the fields :func:`load_controller` needs."""
    where = manifest_path(path)
    if not where.is_file():
        raise DataFormatError(where, "file", "the manifest save_controller writes beside the controller (verify=False only for development)", "missing")
    try:
        record = json.loads(where.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataFormatError(where, "file", "a JSON manifest written by save_controller", f"unreadable ({exc})") from None
    if not isinstance(record, dict) or record.get("format") != MANIFEST_FORMAT:
        raise DataFormatError(where, "format", repr(MANIFEST_FORMAT), record.get("format") if isinstance(record, dict) else type(record).__name__)
    digest = record.get("sha256")
    if not isinstance(digest, str) or len(digest) != 64:
        raise DataFormatError(where, "sha256", "the 64 hex digits of the controller's sha256", digest)
    return record


def read_verified(path: Path, verify: bool, fs: float | None = None, n_channels: int | None = None) -> tuple[bytes, dict | None]:
    """The bytes of a controller file of any format and, with ``verify``, its manifest record,
    after checking the sha256 of exactly these bytes and the recording setup (``fs``,
    ``n_channels``): nothing of the file is loaded (run) before this passes."""
    if not path.is_file():
        raise DataFormatError(path, "file", "a controller saved by python -m deltacl.export", "no such file")
    data = path.read_bytes()
    if not verify:
        return data, None
    record = read_manifest(path)
    digest = hashlib.sha256(data).hexdigest()
    if digest != record["sha256"]:
        raise DataFormatError(
            path, "sha256", f"{record['sha256']} as recorded in {manifest_path(path).name} (the file changed after export; "
            "a controller is code: load only one from a trusted source)", digest,
        )
    _check_setup(path, record, fs, n_channels)
    return data, record


def load_controller(path: str | Path, fs: float | None = None, n_channels: int | None = None, verify: bool = True) -> torch.jit.ScriptModule:
    """``torch.jit.load`` of a controller, verified first.

    With ``verify`` (the default) the manifest beside the file must exist and its sha256 must
    match the file's bytes, checked *before* loading (a TorchScript file is code); the bytes
    that were hashed are the ones loaded. ``fs`` / ``n_channels``: the recording setup the
    controller must have been built for. ``verify=False`` skips the manifest (development
    only: any file is then loaded and its code run).
    """
    path = Path(path)
    data, record = read_verified(path, verify, fs, n_channels)
    if record is not None:
        if record.get("export_format", "torchscript") != "torchscript":
            raise DataFormatError(path, "export_format", "a TorchScript controller (load an 'export' or 'aoti' package with "
                                  "deltacl.export.formats.load_exported)", record.get("export_format"))
    extra = {METADATA: ""}
    try:
        module = torch.jit.load(io.BytesIO(data), _extra_files=extra)
    except Exception as exc:  # noqa: BLE001 - a damaged archive fails in torch's C++ with many messages
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise DataFormatError(path, "file", "a TorchScript controller saved by python -m deltacl.export", f"unloadable ({type(exc).__name__}: {reason[:200]})") from None
    try:
        found = {k: getattr(module, k) for k in ("fs", "n_channels", "window", "hop", "class_names")}
    except AttributeError as exc:
        raise DataFormatError(path, "file", "a deltacl controller (fs, n_channels, window, hop, class_names)", f"a TorchScript module without them ({exc})") from None
    if record is not None:
        for key, value in found.items():
            if (list(value) if key == "class_names" else value) != record.get(key):
                raise DataFormatError(path, key, f"{record.get(key)!r} as in its manifest", value)
    _check_setup(path, found, fs, n_channels)
    return module


def _check_setup(path: Path, declared: dict, fs: float | None, n_channels: int | None) -> None:
    if fs is not None and float(declared.get("fs", -1)) != float(fs):
        raise DataFormatError(path, "fs", f"a controller built for {fs} Hz", f"{declared.get('fs')} Hz")
    if n_channels is not None and int(declared.get("n_channels", -1)) != int(n_channels):
        raise DataFormatError(path, "n_channels", f"a controller built for {n_channels} channels", declared.get("n_channels"))
