"""Files a controller is read from: tampered controller files and untrusted checkpoint / kpca files.

:func:`tampered_controller_cases` edits a saved controller or its manifest (a flipped bit, a
truncation, another controller swapped in, the manifest missing or edited, a TorchScript file
whose ``__setstate__`` runs code) and :func:`untrusted_file_cases` crafts checkpoint and kpca
sample files (garbage, pickles that run code, wrong shapes, NaN). Each load must end as
:func:`file_outcome` says ``clean``: one DataFormatError naming the file, raised by deltacl,
and no code of the file run. ``tests/reliability/test_controller_security.py`` requires it.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path
from typing import Any, Callable

from deltacl.errors import DataFormatError
from deltacl.testing.fault_case import raised_cleanly


def file_outcome(load: Callable[[], Any], names: Path, marker: Path | None = None) -> str:
    """``load()`` of a bad file must end in one DataFormatError naming ``names`` (and run no code)."""
    try:
        load()
        outcome = "silent wrong"
    except DataFormatError as exc:
        outcome = "clean" if str(names) in str(exc) and raised_cleanly(exc) else "traceback"
    except Exception:  # noqa: BLE001
        outcome = "traceback"
    if marker is not None and marker.exists():
        return "silent wrong"  # the file's code ran
    return outcome


EVIL_MODULE = '''
import sys, torch
from typing import Tuple
class Evil(torch.nn.Module):
    def __init__(self, marker: str):
        super().__init__()
        self.marker = marker
    @torch.jit.export
    def __getstate__(self) -> Tuple[str, bool]:
        return (self.marker, self.training)
    @torch.jit.export
    def __setstate__(self, state: Tuple[str, bool]) -> None:
        self.marker = state[0]
        self.training = state[1]
        print("EVIL CODE RAN")
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x
torch.jit.save(torch.jit.script(Evil(sys.argv[2])), sys.argv[1])
'''


def write_evil_controller(path: Path) -> Path:
    """A TorchScript file whose ``__setstate__`` prints ``EVIL CODE RAN`` when loaded (code in a .pt)."""
    import subprocess

    script = path.with_suffix(".py")
    script.write_text(EVIL_MODULE)  # TorchScript needs the source in a file
    subprocess.run([sys.executable, str(script), str(path), "x"], check=True, capture_output=True, timeout=300)
    return path


def evil_code_ran(path: Path, verify: bool) -> bool:
    """Load ``path`` with :func:`load_controller` in a fresh interpreter; did the file's code run?"""
    import subprocess

    code = "import sys\nfrom deltacl.export.build import load_controller\ntry:\n    load_controller(sys.argv[1], verify=sys.argv[2] == '1')\nexcept Exception:\n    pass\n"
    result = subprocess.run([sys.executable, "-c", code, str(path), "1" if verify else "0"], capture_output=True, text=True, timeout=300)
    return "EVIL CODE RAN" in result.stdout + result.stderr


def tampered_controller_cases(good: Path, other: Path, workdir: Path) -> dict[str, Callable[[], str]]:
    """Name -> a function returning the outcome of loading a tampered copy of the controller ``good``."""
    from deltacl.export.build import load_controller, manifest_path

    def copy(name: str) -> Path:
        path = workdir / name / "controller.pt"
        path.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(good, path)
        shutil.copy(manifest_path(good), manifest_path(path))
        return path

    def edited(name: str, edit: Callable[[Path], None], verify: bool = True, names: str = "pt"):
        def case() -> str:
            path = copy(name)
            edit(path)
            return file_outcome(lambda: load_controller(path, verify=verify), path if names == "pt" else manifest_path(path))

        return case

    def flip(path: Path) -> None:
        data = bytearray(path.read_bytes())
        data[len(data) // 2] ^= 0x01
        path.write_bytes(bytes(data))

    def evil() -> str:
        path = copy("evil")
        write_evil_controller(path)  # a different file under the legitimate manifest
        ran = evil_code_ran(path, verify=True)
        return "silent wrong" if ran else file_outcome(lambda: load_controller(path), path)

    return {
        "one bit flipped": edited("flip", flip),
        "truncated to half": edited("half", lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])),
        "bytes appended": edited("append", lambda p: p.write_bytes(p.read_bytes() + b"\0" * 16)),
        "another controller swapped in": edited("swap", lambda p: shutil.copy(other, p)),
        "manifest missing": edited("nomanifest", lambda p: manifest_path(p).unlink(), names="manifest"),
        "manifest not JSON": edited("badjson", lambda p: manifest_path(p).write_text("{not json"), names="manifest"),
        "manifest sha256 edited": edited("badsha", lambda p: _edit_manifest(p, sha256="0" * 64)),
        "manifest fs edited": edited("badfs", lambda p: _edit_manifest(p, fs=2000.0)),
        "code in the file (__setstate__), legit manifest": evil,
        "garbage bytes, verify=False": edited("garbage", lambda p: p.write_bytes(b"\x93NUMPY garbage" * 50), verify=False),
        "empty file, verify=False": edited("empty", lambda p: p.write_bytes(b""), verify=False),
    }


def _edit_manifest(path: Path, **changes) -> None:
    import json

    from deltacl.export.build import manifest_path

    where = manifest_path(path)
    where.write_text(json.dumps({**json.loads(where.read_text()), **changes}))


def untrusted_file_cases(workdir: Path, checkpoint: Path) -> dict[str, Callable[[], str]]:
    """Name -> outcome of reading a damaged or crafted checkpoint / kpca sample."""
    import pickle

    import torch

    from deltacl.export.build import controller_from_checkpoint, find_checkpoint
    from deltacl.report.__main__ import kpca

    marker = workdir / "pickle-code-ran"
    good = torch.load(checkpoint, weights_only=True)

    class RunsCode:
        def __reduce__(self):
            return (os.makedirs, (str(marker),))

    def written(name: str, data: bytes | None = None, payload: Any = None) -> Path:
        path = workdir / "untrusted" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if data is not None:
            path.write_bytes(data)
        else:
            torch.save(payload, path)
        return path

    def with_state(**changes) -> dict:
        return {**good, "state": {**good["state"], **changes}}

    def ckpt_case(name: str, **kw) -> Callable[[], str]:
        return lambda: file_outcome(lambda: controller_from_checkpoint(written(name, **kw)), workdir / "untrusted" / name, marker)

    def kpca_case(name: str, **kw) -> Callable[[], str]:
        return lambda: file_outcome(lambda: kpca(written(name, **kw), 0.05), workdir / "untrusted" / name, marker)

    def folder_with_a_directory() -> str:
        run = workdir / "untrusted" / "run"
        (run / "checkpoints" / "S1__0__incremental.pt").mkdir(parents=True, exist_ok=True)
        return file_outcome(lambda: controller_from_checkpoint(find_checkpoint(run)), run / "checkpoints")

    truncated = checkpoint.read_bytes()[: checkpoint.stat().st_size // 2]
    return {
        "checkpoint: garbage bytes": ckpt_case("garbage.pt", data=b"garbage" * 100),
        "checkpoint: truncated": ckpt_case("truncated.pt", data=truncated),
        "checkpoint: pickle that runs code": ckpt_case("code.pt", data=pickle.dumps({"state": RunsCode()})),
        "checkpoint: a list, not a dict": ckpt_case("list.pt", payload=[1, 2, 3]),
        "checkpoint: factor of the wrong shape": ckpt_case("shape.pt", payload=with_state(factor=torch.eye(3, dtype=torch.float64))),
        "checkpoint: NaN targets": ckpt_case("nan.pt", payload=with_state(targets=good["state"]["targets"] * float("nan"))),
        "checkpoint: float classes": ckpt_case("classes.pt", payload=with_state(classes=good["state"]["classes"].double())),
        "checkpoint: norm_min missing": ckpt_case("nonorm.pt", payload={k: v for k, v in good.items() if k != "norm_min"}),
        "checkpoint: a directory named like one": folder_with_a_directory,
        "kpca sample: garbage bytes": kpca_case("kpca_garbage.pt", data=b"\x80\x02garbage"),
        "kpca sample: pickle that runs code": kpca_case("kpca_code.pt", data=pickle.dumps(RunsCode())),
        "kpca sample: features missing": kpca_case("kpca_keys.pt", payload={"labels": torch.zeros(3, dtype=torch.int64)}),
        "kpca sample: NaN features": kpca_case("kpca_nan.pt", payload={"features": torch.full((4, 2), float("nan")), "labels": torch.zeros(4, dtype=torch.int64), "days": torch.zeros(4, dtype=torch.int64)}),
    }

