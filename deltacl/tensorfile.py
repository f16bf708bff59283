"""Reading ``torch.save`` files that may be damaged or crafted: one error, naming the file.

Every ``.pt`` file deltacl reads back (stream checkpoints, the report's kpca samples) holds
plain tensors, numbers, strings, lists and dicts, so it is read with
``torch.load(weights_only=True)``, which refuses to run pickled code. What such a file
*contains* is still untrusted: callers check the fields they use.

Example:
    >>> import tempfile, pathlib
    >>> bad = pathlib.Path(tempfile.mkdtemp()) / "x.pt"
    >>> _ = bad.write_bytes(b"not a checkpoint")
    >>> load_tensors(bad, "a checkpoint")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    deltacl.errors.DataFormatError: .../x.pt: field 'file': expected a checkpoint, got unreadable (...)
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import torch

from deltacl.errors import DataFormatError


def load_tensors(path: str | Path, what: str) -> Any:
    """``torch.load(path, weights_only=True)``; any failure is one :class:`DataFormatError`.

    Args:
        what: what the file should be, for the message (e.g. "a deltacl checkpoint").
    """
    path = Path(path)
    if not path.is_file():
        raise DataFormatError(path, "file", what, "no such file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch's notes on odd pickle protocols: the file is refused or fine either way
            return torch.load(path, weights_only=True, map_location="cpu")
    except Exception as exc:  # noqa: BLE001 - unpickling fails in many types; all mean "not this format"
        text = str(exc).strip()
        reason = text.splitlines()[0][:200] if text else ""
        raise DataFormatError(path, "file", what, f"unreadable ({type(exc).__name__}: {reason})") from None

