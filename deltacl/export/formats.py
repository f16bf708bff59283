"""Three deployment formats of one controller, one manifest, one verified loader.

* ``torchscript`` (``controller.pt``, the default): :func:`deltacl.export.build.save_controller`.
* ``export`` (``controller.pt2``): a ``torch.export`` package (``torch.export.pt2_archive``)
  of three ExportedPrograms, ``step``, ``calibrate`` and ``update``
  (:mod:`deltacl.export.program`), core ATen opset, verified by ``ep.validate()``; the state
  is the programs' mutable buffers. Needs Python and torch on the device.
* ``aoti`` (``controller.pt2``): the same three programs compiled by AOTInductor into
  shared objects in one package, plus the ExportedPrograms (the Python loader takes the
  initial state from them). C++ runs ``step`` with ``torch::inductor::AOTIModelPackageLoader``
  (``examples/cpp/stream_aoti``): no Python, no TorchScript. Compiling needs a C++ compiler
  on the build machine; the package runs only on the CPU architecture and torch version it was
  compiled for.

Every format writes the same manifest beside the file (:func:`deltacl.export.build.manifest`,
with ``export_format``), and :func:`load_exported` checks it before loading, as
:func:`~deltacl.export.build.load_controller` does. A loaded ``export`` / ``aoti`` package is
an :class:`ExportedController`: ``step``, ``reset``, ``calibrate`` (also as ``renormalize``),
``update`` and the attributes of the TorchScript controller (``self_train`` is TorchScript
only: :data:`SELF_TRAIN_NOT_EXPORTED`), its three programs bound to one set of state
tensors (so a daily update changes what the next tick computes).
"""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path
from typing import Any, Callable, Dict, List, Tuple

import torch

from deltacl.errors import DataFormatError, DeltaclError
from deltacl.export import build
from deltacl.export.checks import check_block, check_labels, check_windows
from deltacl.export.controller import Controller
from deltacl.export.program import DAILY_CODES, PROGRAMS, export_programs

FORMATS = ("torchscript", "export", "aoti")
#: The file name ending each format's file gets by default.
SUFFIX = {"torchscript": ".pt", "export": ".pt2", "aoti": ".pt2"}
#: AOTInductor settings: no folding or inlining of (uniform-valued or small) state into code (a daily update changes
#: it), one thread (the device's tick; also bit-stable reductions).
AOTI_CONFIGS: Dict[str, Any] = {"joint_graph_constant_folding": False, "always_keep_tensor_constants": True, "cpp.threads": 1}


#: Why an ``export`` / ``aoti`` package has no self-training program (measured with torch 2.13).
SELF_TRAIN_NOT_EXPORTED = (
    "Controller.self_train runs only in the TorchScript controller (--format torchscript): torch.export cannot express "
    "the selection rule select_confident, whose result has a data-dependent size (GuardOnDataDependentSymNode: Could not "
    "guard on data-dependent expression Eq(u0, 1), at `if not bool(torch.isfinite(scores).all())` in "
    "deltacl/learners/pseudo_labels.py; its per-class cap `candidates.numel() > cap` and the selected windows' count k are "
    "data-dependent too); nothing was changed"
)


class ExportError(DeltaclError, RuntimeError):
    """A controller could not be exported in the requested format (one line: what and why)."""


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text.splitlines()[0][:300] if text else ''}"


def cxx_compiler() -> str:
    """The C++ compiler AOTInductor will use, or :class:`ExportError` (one line) when none exists."""
    from torch._inductor import cpp_builder

    try:
        compiler = cpp_builder.get_cpp_compiler()
    except Exception as exc:  # noqa: BLE001 - torch raises its own InvalidCxxCompiler
        raise ExportError(f"--format aoti needs a C++ compiler and none was found ({_first_line(exc)}); install g++ or clang++, or set CXX") from None
    if shutil.which(compiler) is None:
        raise ExportError(f"--format aoti needs a C++ compiler: {compiler!r} (from CXX or torch's search list) is not an executable on PATH; install g++ or clang++, or set CXX")
    return compiler


def aoti_metadata(controller: Controller) -> Dict[str, str]:
    """What the C++ program reads with ``loader.get_metadata()`` (strings)."""
    return {
        "deltacl.fs": repr(controller.fs),
        "deltacl.n_channels": str(controller.n_channels),
        "deltacl.hop": str(controller.hop),
        "deltacl.window": str(controller.window),
        "deltacl.class_names": ",".join(controller.class_names),
        "deltacl.safe_gesture": str(controller.safe_gesture),
        "deltacl.fault_limit": repr(controller.fault_limit),
        "deltacl.config_hash": controller.config_hash,
    }


def _package_bytes(programs, aoti_files=None, extra: Dict[str, str] | None = None) -> bytes:
    from torch.export.pt2_archive._package import package_pt2

    buffer = io.BytesIO()
    package_pt2(buffer, exported_programs=programs, aoti_files=aoti_files, extra_files=extra)
    return buffer.getvalue()


def _compile(programs, controller: Controller, out: Path) -> Dict[str, List[str]]:
    """AOTInductor-compile each program; one-line errors for no compiler and a failed compile."""
    cxx_compiler()
    files = {}
    options = AOTI_CONFIGS | {"aot_inductor.package": True, "aot_inductor.metadata": aoti_metadata(controller)}
    for name, ep in programs.items():
        try:
            files[name] = torch._inductor.aot_compile(ep.module(), ep.example_inputs[0], options=options)
        except Exception as exc:  # noqa: BLE001 - lowering, codegen or the C++ build
            raise ExportError(f"{out}: AOTInductor could not compile the controller's {name!r} program ({_first_line(exc)})") from None
    return files


def save_exported(controller: Controller, out: str | Path, export_format: str = "torchscript", source: Path | None = None) -> Path:
    """Write ``out`` in ``export_format`` and its manifest (both atomically, the file first)."""
    if export_format not in FORMATS:
        raise ExportError(f"unknown export format {export_format!r}; choose one of {list(FORMATS)}")
    if export_format == "torchscript":
        return build.save_controller(controller, out, source)
    out = build.prepare_out_path(out)
    meta = build.metadata(controller, source or out, export_format)
    try:
        programs = export_programs(controller)
    except Exception as exc:  # noqa: BLE001 - a graph break or a verifier failure
        raise ExportError(f"{out}: torch.export of the controller failed ({_first_line(exc)})") from None
    extra = {build.METADATA: json.dumps(meta, indent=2)}
    aoti_files = _compile(programs, controller, out) if export_format == "aoti" else None
    data = _package_bytes(programs, aoti_files, extra)
    if aoti_files is not None:
        _check_state_is_bindable(data, out)
    record = build.manifest(controller, data, source or out, export_format) | {"file": out.name}
    build._atomic_write(out, data)
    build._atomic_write(build.manifest_path(out), (json.dumps(record, indent=2, sort_keys=True) + "\n").encode())
    return out


def _used_state(ep: torch.export.ExportedProgram) -> set:
    """State names the program's graph reads (placeholders with users) or writes."""
    signature = ep.graph_signature
    used = {node.name for node in ep.graph.nodes if node.op == "placeholder" and node.users}
    read = {name for inp, name in signature.inputs_to_buffers.items() if inp in used}
    return read | set(signature.buffers_to_mutate.values())


def _check_state_is_bindable(data: bytes, out: Path) -> None:
    """Every state tensor a compiled program uses must be a constant the loader can bind."""
    contents = _load_pt2(data, out)
    for name in PROGRAMS:
        missing = _used_state(contents.exported_programs[name]) - set(contents.aoti_runners[name].get_constant_fqns())
        if missing:
            raise ExportError(f"{out}: AOTInductor folded the state {sorted(missing)} of the {name!r} program into code; a daily update could not change it")


def _load_pt2(data: bytes, path: Path):
    from torch.export.pt2_archive._package import load_pt2

    try:
        return load_pt2(io.BytesIO(data))
    except Exception as exc:  # noqa: BLE001 - a damaged archive fails in many ways
        raise DataFormatError(path, "file", "a controller package saved by python -m deltacl.export --format export/aoti", f"unloadable ({_first_line(exc)})") from None


# -- loading ------------------------------------------------------------------------------------
def load_exported(path: str | Path, fs: float | None = None, n_channels: int | None = None, verify: bool = True):
    """Load a controller of any format, its manifest checked first (as :func:`load_controller`).

    ``torchscript`` gives the ``torch.jit`` module; ``export`` and ``aoti`` an
    :class:`ExportedController` with the same methods and attributes.
    """
    path = Path(path)
    data, record = build.read_verified(path, verify, fs, n_channels)
    if record is not None:
        export_format = record.get("export_format", "torchscript")
    else:
        from torch.export.pt2_archive import is_pt2_package

        export_format = "pt2" if is_pt2_package(io.BytesIO(data)) else "torchscript"
    if export_format == "torchscript":
        return build.load_controller(path, fs=fs, n_channels=n_channels, verify=verify)
    contents = _load_pt2(data, path)
    if build.METADATA not in contents.extra_files or any(n not in contents.exported_programs for n in PROGRAMS):
        raise DataFormatError(path, "file", f"a deltacl controller package (programs {list(PROGRAMS)} and {build.METADATA})", sorted(contents.exported_programs))
    meta = json.loads(contents.extra_files[build.METADATA])
    found_format = meta.get("export_format")
    if record is not None:
        if found_format != export_format:
            raise DataFormatError(path, "export_format", f"{export_format!r} as in its manifest", found_format)
        for key in ("fs", "n_channels", "window", "hop", "class_names"):
            if meta.get(key) != record.get(key):
                raise DataFormatError(path, key, f"{record.get(key)!r} as in its manifest", meta.get(key))
    build._check_setup(path, meta, fs, n_channels)
    if found_format == "aoti" and any(n not in contents.aoti_runners for n in PROGRAMS):
        raise DataFormatError(path, "file", f"an AOTInductor package with the models {list(PROGRAMS)}", sorted(contents.aoti_runners))
    return ExportedController(contents, meta, found_format)


class ExportedController:
    """An ``export`` / ``aoti`` package: the TorchScript controller's interface in Python.

    ``step(block) -> (gesture, raw, scores)`` (``(-1, -1, empty)`` until the window is full),
    ``reset()`` (applied with the next tick), ``calibrate(features)``, ``update(features,
    labels)``; ``n_faults``, ``n_fault_ticks``, ``faulted`` and the model tensors
    (``norm_min64``, ``factor``, ``targets``, ``weights64``, ``seen``) read the shared state.
    The daily methods run the same input checks as the TorchScript controller (same
    messages) before the program; the program itself refuses what only its maths can
    detect (not positive-definite, non-finite weights) and then changes nothing.
    """

    def __init__(self, contents, meta: dict, export_format: str) -> None:
        self.export_format = export_format
        self.fs = float(meta["fs"])
        self.n_channels = int(meta["n_channels"])
        self.window = int(meta["window"])
        self.hop = int(meta["hop"])
        self.n_vote = int(meta["n_vote"])
        self.class_names: List[str] = list(meta["class_names"])
        self.n_labels = len(self.class_names)
        self.fault_limit = float(meta["fault_limit"])
        self.safe_gesture = int(meta["safe_gesture"])
        self.config_hash = meta.get("config_hash", "")
        self.version = meta.get("deltacl_version", "")
        self.dtype = getattr(torch, meta["dtype"])
        step_ep = contents.exported_programs["step"]
        # one set of state tensors for all programs (the step's holds every name); clone keeps the
        # strides the programs were compiled for (weights64 is LAPACK's column-major result)
        self.state: Dict[str, torch.Tensor] = {k: v.detach().clone() for k, v in step_ep.state_dict.items()}
        self._programs: Dict[str, Callable] = {}
        for name in PROGRAMS:
            if export_format == "aoti":
                runner = contents.aoti_runners[name]
                fqns = runner.get_constant_fqns()
                runner.load_constants({k: self.state[k] for k in fqns}, check_full_update=True, user_managed=True)
                self._programs[name] = runner
            else:
                module = contents.exported_programs[name].module()
                for key, _ in list(module.named_buffers()):
                    prefix, _, leaf = key.rpartition(".")
                    owner = module.get_submodule(prefix) if prefix else module
                    owner._buffers[leaf] = self.state[key]
                self._programs[name] = module
        self._reset_next = True
        self._yes, self._no = torch.tensor(True), torch.tensor(False)

    # -- streaming
    def reset(self) -> None:
        """Forget the signal history with the next tick (the program's ``reset`` input)."""
        self._reset_next = True

    def step(self, block: torch.Tensor) -> Tuple[int, int, torch.Tensor]:
        check_block(block, self.hop, self.n_channels)
        out = self._programs["step"](block.to(self.dtype).contiguous(), self._yes if self._reset_next else self._no)
        self._reset_next = False
        gesture, raw, scores = int(out[0]), int(out[1]), out[2]
        if raw < 0:
            return -1, -1, torch.empty(0, dtype=self.dtype)
        return gesture, raw, scores

    @property
    def n_faults(self) -> int:
        return int(self.state["s.n_faults"])

    @property
    def n_fault_ticks(self) -> int:
        return int(self.state["s.n_fault_ticks"])

    @property
    def faulted(self) -> bool:
        return not self._reset_next and bool(self.state["s.faulted"])

    def __getattr__(self, name: str) -> torch.Tensor:
        state = self.__dict__.get("state", {})
        if f"c.{name}" in state:
            return state[f"c.{name}"]
        raise AttributeError(f"{type(self).__name__} has no attribute {name!r}")

    # -- the daily calibration
    def calibrate(self, features: torch.Tensor) -> None:
        check_windows("Controller.calibrate", features, self.n_channels, self.fault_limit)
        self._daily("calibrate", "Controller.calibrate", features.to(torch.float64).contiguous())

    def update(self, features: torch.Tensor, labels: torch.Tensor) -> None:
        check_windows("Controller.update", features, self.n_channels, self.fault_limit)
        check_labels(labels, features.size(0), self.n_labels)
        self._daily("update", "Controller.update", features.to(torch.float64).contiguous(), labels.to(torch.int64).contiguous())

    def renormalize(self, features: torch.Tensor) -> None:
        """:meth:`Controller.renormalize`: the same method as :meth:`calibrate` (no model weight changes)."""
        self.calibrate(features)

    def self_train(self, features: torch.Tensor, threshold: float, class_cap: float) -> int:
        """Not in the ``export`` / ``aoti`` packages: use the TorchScript controller (:data:`SELF_TRAIN_NOT_EXPORTED`)."""
        raise NotImplementedError(SELF_TRAIN_NOT_EXPORTED)

    def _daily(self, name: str, where: str, *inputs: torch.Tensor) -> None:
        out = self._programs[name](*inputs)
        code = int(out[0] if isinstance(out, (list, tuple)) else out)
        if code:
            kind = RuntimeError if code >= 4 else ValueError
            raise kind(f"{where}: {DAILY_CODES[code]}; nothing was changed")
