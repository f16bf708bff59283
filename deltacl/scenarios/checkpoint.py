"""Stream checkpoints: the one place that knows their names, keys and checks.

A run writes, per subject, setting and order group, the final model of the group's first
order as ``checkpoints/{subject}__{order}__{setting}.pt`` (:func:`checkpoint_name`), with
what a deployment needs: the learner's name and state dict, the min-max statistics it was
last used with and where they came from (``norm_source``), the signal chain's settings
(:meth:`~deltacl.signal.chain.SignalChain.describe`) and the recording's fs, mains, channel
count and class names. Plain tensors, strings and numbers only, written atomically
(:func:`save_checkpoint`); read back with ``torch.load(weights_only=True)`` and checked
field by field (:func:`read_checkpoint`), so a file that is not a deltacl checkpoint ends
in one :class:`~deltacl.errors.DataFormatError` naming the file and the field.

Example:
    >>> checkpoint_name("P01", "0-1-2", "incremental"), setting_glob("incremental")
    ('P01__0-1-2__incremental.pt', '*__incremental.pt')
    >>> import tempfile, pathlib
    >>> find_checkpoint(pathlib.Path(tempfile.mkdtemp()))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    deltacl.errors.DataFormatError: ...: field 'checkpoints': expected a checkpoint file or a run folder with checkpoints/*.pt, got neither
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

import torch

from deltacl.errors import ConfigError, DataFormatError
from deltacl.learners.base import Learner
from deltacl.scenarios.run_folder import atomic_torch_save
from deltacl.signal.chain import SignalChain
from deltacl.signal.normalize import MinMaxStats
from deltacl.tensorfile import load_tensors

#: The run folder's checkpoint folder.
FOLDER = "checkpoints"
#: The keys export needs (a run also writes ``subject``, ``learner``, ``norm_source``).
REQUIRED_KEYS = ("state", "chain", "fs", "powerline", "n_channels", "class_names", "norm_min", "norm_max")
#: The signal chain's settings export needs (``round_to_samples`` is absent in deltacl 0.1 files).
CHAIN_KEYS = ("filter_mode", "notch_quality", "band", "band_order", "window_ms", "hop_ms")
WRITTEN_BY_A_RUN = "a deltacl checkpoint written by a run (python -m deltacl ...)"


def checkpoint_name(subject: str, order: str, setting: str, budget: str = "") -> str:
    """File name of a group's checkpoint: ``{subject}__{order}__{setting}.pt``; a unit of a
    calibration budget axis (``budget``: its tag, e.g. ``later0``, :mod:`deltacl.scenarios.budget`)
    ``{subject}__{order}__{budget}__{setting}.pt`` (still matched by :func:`setting_glob`)."""
    return f"{subject}__{order}__{budget}__{setting}.pt" if budget else f"{subject}__{order}__{setting}.pt"


def setting_glob(setting: str) -> str:
    """Glob of every checkpoint of one setting (any subject, any order)."""
    return f"*__{setting}.pt"


def checkpoints_of(run_dir: Path, setting: str) -> list[Path]:
    """The checkpoint files of ``setting`` in a run folder, sorted by name."""
    return sorted(p for p in (Path(run_dir) / FOLDER).glob(setting_glob(setting)) if p.is_file())


def save_checkpoint(
    path: Path, learner: Learner, *, subject: str, stats: MinMaxStats, norm_source: str, chain: SignalChain, signal_meta: dict[str, Any]
) -> None:
    """Write the final model of a stream and what a deployment needs (module docstring).

    Args:
        signal_meta: the recording's ``fs``, ``powerline``, ``n_channels``, ``class_names``.
        stats: the min-max statistics the model was last used with, from ``norm_source``.
    """
    payload = {
        **signal_meta,
        "subject": subject,
        "learner": learner.name,
        "state": learner.state_dict(),
        "norm_min": stats.minimum.clone(),
        "norm_max": stats.maximum.clone(),
        "norm_source": norm_source,
        "chain": chain.describe(),
    }
    atomic_torch_save(payload, path)  # temp file with the pid, no partial file on a full disk


def find_checkpoint(source: str | Path, setting: str = "incremental", subject: str | None = None) -> Path:
    """``source`` is a checkpoint file or a run folder holding exactly one match in ``checkpoints/``."""
    source = Path(source)
    if source.is_file():
        return source
    folder = source / FOLDER
    if not folder.is_dir():
        raise DataFormatError(source, FOLDER, f"a checkpoint file or a run folder with {FOLDER}/*.pt", "neither")
    candidates = [p for p in checkpoints_of(source, setting) if subject is None or p.name.startswith(f"{subject}__")]
    if not candidates:
        raise DataFormatError(folder, FOLDER, f"a checkpoint of setting {setting!r}" + (f" for subject {subject}" if subject else ""), sorted(p.name for p in folder.glob("*.pt")))
    if len(candidates) > 1:
        raise DataFormatError(folder, FOLDER, "exactly one match: pass a checkpoint file or --subject", [p.name for p in candidates])
    return candidates[0]


def exact_learner_class(ckpt: dict[str, Any]) -> type:
    """The registered class of ``ckpt["learner"]``; it must be of the RLSC family with an exact update."""
    from deltacl.learners import registry
    from deltacl.learners.rlsc import RLSC

    name = ckpt.get("learner")
    cls = registry().get(name) if isinstance(name, str) else None
    if cls is None or not issubclass(cls, RLSC) or getattr(cls, "update_rule", None) != "exact":
        family = sorted(n for n, c in registry().items() if issubclass(c, RLSC) and getattr(c, "update_rule", None) == "exact")
        raise ConfigError("learner", f"an RLSC-family learner with an exact update ({', '.join(family)}) for the on-device update", name)
    return cls


# -- reading an untrusted checkpoint -----------------------------------------------------------
def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """A stream checkpoint, every field the controller uses checked (shapes, dtypes, finite)."""
    path = Path(path)
    ckpt = load_tensors(path, WRITTEN_BY_A_RUN)
    if not isinstance(ckpt, dict):
        raise DataFormatError(path, "file", WRITTEN_BY_A_RUN, type(ckpt).__name__)
    for key in REQUIRED_KEYS:
        if key not in ckpt:
            raise DataFormatError(path, key, WRITTEN_BY_A_RUN, "missing")
    state, chain = ckpt["state"], ckpt["chain"]
    if not isinstance(state, dict):
        raise DataFormatError(path, "state", "the learner's state dict", type(state).__name__)
    exact_learner_class(ckpt)
    if not isinstance(chain, dict) or any(k not in chain for k in CHAIN_KEYS):
        raise DataFormatError(path, "chain", f"the signal chain's settings {list(CHAIN_KEYS)}", chain if not isinstance(chain, dict) else sorted(chain))
    names = ckpt["class_names"]
    if not isinstance(names, (list, tuple)) or not names or not all(isinstance(n, str) for n in names):
        raise DataFormatError(path, "class_names", "a non-empty list of class names", names)
    n_channels = int(_number(path, "n_channels", ckpt["n_channels"], "a positive channel count", lambda v: v >= 1 and float(v).is_integer()))
    _number(path, "fs", ckpt["fs"], "a positive sampling rate in Hz", lambda v: v > 0)
    if ckpt["powerline"] is not None:  # None: the recordings declared none (then the chain has no notch)
        _number(path, "powerline", ckpt["powerline"], "a positive mains frequency in Hz, or None", lambda v: v > 0)
    for key in ("norm_min", "norm_max"):
        _tensor(path, key, ckpt[key], (n_channels,))
    _check_model_state(path, state, n_channels, len(names))
    return ckpt


def fit_intercept_of(path: Path, state: dict) -> bool:
    """``state["fit_intercept"]`` (0-d bool or 0/1); absent = False (no constant feature)."""
    value = state.get("fit_intercept", False)
    if isinstance(value, torch.Tensor) and value.numel() == 1:
        value = value.item()
    if value not in (0, 1, True, False) or isinstance(value, float) and not value.is_integer():
        raise DataFormatError(path, "state.fit_intercept", "a 0-d bool or 0/1 tensor", value)
    return bool(value)


def has_random_features(state: dict) -> bool:
    """Whether the learner's state maps its inputs through random Fourier features (``omega``, ``phase``)."""
    return "omega" in state or "phase" in state


def _check_model_state(path: Path, state: dict, n_channels: int, n_labels: int) -> None:
    """The learner's tensors fit each other, the channels and the class names."""
    n_inputs = n_channels
    if has_random_features(state):
        omega = _tensor(path, "state.omega", state.get("omega"), (n_channels, None))
        _tensor(path, "state.phase", state.get("phase"), (omega.shape[1],))
        n_inputs = omega.shape[1]
    m = n_inputs + int(fit_intercept_of(path, state))
    factor = _tensor(path, "state.factor", state.get("factor"), (m, m))
    if not bool((torch.diagonal(factor) != 0).all()):
        raise DataFormatError(path, "state.factor", "an upper Cholesky factor (non-zero diagonal)", "a singular matrix")
    classes = _tensor(path, "state.classes", state.get("classes"), (None,), floating=False)
    _tensor(path, "state.targets", state.get("targets"), (m, classes.numel()))
    if classes.numel() == 0 or int(classes.min()) < 0 or int(classes.max()) >= n_labels or classes.unique().numel() != classes.numel():
        raise DataFormatError(path, "state.classes", f"distinct labels in [0, {n_labels - 1}] (one per class name)", classes.tolist())
    _number(path, "state.forgetting", state.get("forgetting"), "a forgetting factor in (0, 1]", lambda v: 0 < v <= 1)


def _tensor(path: Path, field: str, value: Any, shape: tuple[int | None, ...], floating: bool = True) -> torch.Tensor:
    """``value`` must be a finite tensor of ``shape`` (None = any size) and kind; returns it."""
    kind = "floating-point" if floating else "integer"
    expected = f"a finite {kind} tensor of shape ({', '.join('n' if s is None else str(s) for s in shape)})"
    if not isinstance(value, torch.Tensor):
        raise DataFormatError(path, field, expected, type(value).__name__)
    ok_kind = value.is_floating_point() if floating else (not value.is_floating_point() and not value.is_complex() and value.dtype != torch.bool)
    if not ok_kind or value.dim() != len(shape) or any(s is not None and s != n for s, n in zip(shape, value.shape)):
        raise DataFormatError(path, field, expected, f"{str(value.dtype).replace('torch.', '')} {tuple(value.shape)}")
    if floating and not bool(torch.isfinite(value).all()):
        raise DataFormatError(path, field, expected, "non-finite values")
    return value


def _number(path: Path, field: str, value: Any, expected: str, ok: Callable[[float], bool]) -> float:
    if isinstance(value, torch.Tensor) and value.numel() == 1 and not value.is_complex():
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or not ok(value):
        raise DataFormatError(path, field, expected, value if isinstance(value, (int, float, str)) else type(value).__name__)
    return value
