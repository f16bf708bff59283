"""Build, save and load the TorchScript controller from a run's checkpoint.

Example (from a run folder)::

    python -m deltacl.export outputs/2026-12-14/17-00-00 --out controller.pt
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import torch

import deltacl
from deltacl.errors import ConfigError, DataFormatError
from deltacl.export.controller import Controller
from deltacl.signal.chain import SignalChain

METADATA = "metadata.json"


def find_checkpoint(source: str | Path, setting: str = "incremental", subject: str | None = None) -> Path:
    """``source`` is a checkpoint file or a run folder holding ``checkpoints/*.pt``."""
    source = Path(source)
    if source.is_file():
        return source
    folder = source / "checkpoints"
    if not folder.is_dir():
        raise DataFormatError(source, "checkpoints", "a checkpoint file or a run folder with checkpoints/*.pt", "neither")
    candidates = sorted(p for p in folder.glob(f"*__{setting}.pt") if subject is None or p.name.startswith(f"{subject}__"))
    if not candidates:
        raise DataFormatError(folder, "checkpoints", f"a checkpoint of setting {setting!r}" + (f" for subject {subject}" if subject else ""), sorted(p.name for p in folder.glob("*.pt")))
    if len(candidates) > 1:
        raise DataFormatError(folder, "checkpoints", "exactly one match: pass a checkpoint file or --subject", [p.name for p in candidates])
    return candidates[0]


def config_hash(run_dir: Path) -> str:
    config = run_dir / "config.yaml"
    return hashlib.sha256(config.read_bytes()).hexdigest()[:16] if config.is_file() else ""


def controller_from_checkpoint(path: str | Path, n_vote: int = 5, dtype: torch.dtype = torch.float32) -> Controller:
    """A :class:`Controller` holding the checkpoint's model, statistics and signal chain."""
    path = Path(path)
    ckpt = torch.load(path, weights_only=True)
    for key in ("state", "chain", "fs", "powerline", "n_channels", "class_names", "norm_min", "norm_max"):
        if key not in ckpt:
            raise DataFormatError(path, key, "a deltacl checkpoint written by a run (python -m deltacl ...)", "missing")
    state, chain_cfg = ckpt["state"], ckpt["chain"]
    if "factor" not in state:
        raise ConfigError("learner", "an RLSC-family learner (rlsc, rf_rlsc) for the on-device exact update", ckpt.get("learner"))
    if chain_cfg["filter_mode"] != "causal":
        warnings.warn(
            f"{path}: the model was trained on {chain_cfg['filter_mode']} features but the controller filters causally; "
            "train with preprocessing=causal for decisions that match the offline pipeline",
            stacklevel=2,
        )
    chain = SignalChain(
        mode="causal",
        notch_quality=chain_cfg["notch_quality"],
        band_low=chain_cfg["band"][0],
        band_high=chain_cfg["band"][1],
        band_order=chain_cfg["band_order"],
        window_ms=chain_cfg["window_ms"],
        hop_ms=chain_cfg["hop_ms"],
    )
    fs = float(ckpt["fs"])
    window, hop = chain.window_samples(fs)
    return Controller(
        sos=chain.sos(fs, float(ckpt["powerline"])),
        fs=fs,
        n_channels=int(ckpt["n_channels"]),
        window=window,
        hop=hop,
        norm_min=ckpt["norm_min"],
        norm_max=ckpt["norm_max"],
        omega=state.get("omega"),
        phase=state.get("phase"),
        factor=state["factor"],
        targets=state["targets"],
        classes=state["classes"],
        class_names=list(ckpt["class_names"]),
        forgetting=float(state["forgetting"]),
        n_vote=n_vote,
        config_hash=config_hash(path.parent.parent),
        version=deltacl.__version__,
        dtype=dtype,
    )


def metadata(controller: Controller, source: Path) -> dict:
    return {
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
    }


def save_controller(controller: Controller, out: str | Path, source: Path | None = None) -> Path:
    """Script and save; the metadata also travels as ``metadata.json`` inside the archive."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    scripted = torch.jit.script(controller)
    tmp = out.with_name(f".{out.name}.tmp")
    torch.jit.save(scripted, str(tmp), _extra_files={METADATA: json.dumps(metadata(controller, source or out), indent=2)})
    tmp.replace(out)
    return out


def load_controller(path: str | Path, fs: float | None = None, n_channels: int | None = None) -> torch.jit.ScriptModule:
    """``torch.jit.load`` with a check of the recording setup the controller was built for."""
    path = Path(path)
    if not path.is_file():
        raise DataFormatError(path, "file", "a controller saved by python -m deltacl.export", "no such file")
    extra = {METADATA: ""}
    module = torch.jit.load(str(path), _extra_files=extra)
    meta = json.loads(extra[METADATA] or "{}")
    if fs is not None and float(meta.get("fs", -1)) != float(fs):
        raise DataFormatError(path, "fs", f"a controller built for {fs} Hz", f"{meta.get('fs')} Hz")
    if n_channels is not None and int(meta.get("n_channels", -1)) != int(n_channels):
        raise DataFormatError(path, "n_channels", f"a controller built for {n_channels} channels", meta.get("n_channels"))
    return module
