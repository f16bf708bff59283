"""``python -m deltacl.export <run folder or checkpoint> --out controller.pt [--format torchscript|export|aoti]``."""

from __future__ import annotations

import argparse
import sys
import warnings

import torch

from deltacl.errors import DeltaclError
from deltacl.export.build import controller_from_checkpoint, manifest_path
from deltacl.scenarios.checkpoint import find_checkpoint
from deltacl.export.formats import FORMATS, SUFFIX, save_exported
from deltacl.export.controller import DEFAULT_FAULT_LIMIT, DEFAULT_SAFE_GESTURE
from deltacl.export.settings import EXPORT_DTYPES, EXPORT_SETTINGS, check_n_vote


def n_vote_argument(text: str) -> int:
    try:
        return check_n_vote(int(text), "--n-vote")
    except (ValueError, DeltaclError) as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deltacl.export", description=__doc__)
    parser.add_argument("source", help="a run folder (its checkpoints/) or one checkpoint .pt file")
    parser.add_argument("--out", default=None, help="where to write the controller (default controller.pt, or controller.pt2 for export / aoti)")
    parser.add_argument("--format", default="torchscript", choices=list(FORMATS),
                        help="torchscript (default): a TorchScript .pt; export: a torch.export .pt2 package; aoti: AOTInductor-compiled .pt2 (needs a C++ compiler)")
    parser.add_argument("--setting", default="incremental", choices=list(EXPORT_SETTINGS), help="which stream's final model")
    parser.add_argument("--subject", default=None, help="subject to export when the run holds several")
    parser.add_argument("--n-vote", type=n_vote_argument, default=5, help="majority vote over this many recent decisions")
    parser.add_argument("--dtype", default="float32", choices=list(EXPORT_DTYPES), help="dtype of the per-tick computation")
    parser.add_argument("--fault-limit", type=float, default=DEFAULT_FAULT_LIMIT,
                        help="|sample| above this (recording units, e.g. the ADC full scale) is a fault, held and counted (default %(default)g)")
    parser.add_argument("--safe-gesture", default=str(DEFAULT_SAFE_GESTURE),
                        help="label index or class name the hand falls back to while the window holds a fault (default %(default)s = rest)")
    args = parser.parse_args(argv)
    if args.out is None:
        args.out = "controller" + SUFFIX[args.format]
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            warnings.filterwarnings("ignore", message=r".*torch\.jit.*deprecated")  # TorchScript is the chosen target
            ckpt = find_checkpoint(args.source, args.setting, args.subject)
            controller = controller_from_checkpoint(
                ckpt, n_vote=args.n_vote, dtype=getattr(torch, args.dtype), fault_limit=args.fault_limit, safe_gesture=args.safe_gesture
            )
            out = save_exported(controller, args.out, args.format, ckpt)
        for w in caught:
            if "/torch/" in w.filename or w.filename.endswith("copyreg.py"):
                continue  # torch.export / inductor internals (deprecations inside torch), not the user's concern
            print(f"warning: {w.message}", file=sys.stderr)
    except DeltaclError as exc:
        print(f"deltacl.export: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. --out in an unwritable folder, a full disk
        print(f"deltacl.export: error: {exc.filename or args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    size = out.stat().st_size
    print(f"controller written to {out} ({args.format}, {size / 1e6:.2f} MB) from {ckpt}; manifest {manifest_path(out)}")
    print(f"  fs {controller.fs} Hz, {controller.n_channels} channels, window {controller.window} / hop {controller.hop} samples, "
          f"vote over {controller.n_vote}, classes {controller.class_names}")
    print(f"  faults: |sample| > {controller.fault_limit:g} or non-finite is held; safe gesture {controller.class_names[controller.safe_gesture]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
