"""The device's label-free day against the offline learner, on a whole data set: the parity table.

For each learner (RLSC, RF-RLSC at the configs' defaults), each pair of days ``a -> b`` and
each tick dtype: the learner is fit on day ``a``'s calibration split (normalized with its own
min-max statistics) and exported as the TorchScript controller (saved and re-loaded); on day
``b`` the controller runs :meth:`~deltacl.export.controller.Controller.renormalize` and
:meth:`~deltacl.export.controller.Controller.self_train` on the calibration windows, the
offline learner the days scenario's own ``self_training`` step (``min_max_fit`` /
``min_max_apply`` of the day, then :func:`deltacl.scenarios.adaptation.self_train_day`:
the selection of :func:`~deltacl.scenarios.adaptation.self_training_step` and ``learner.update``),
with the scenario's default rule (``scenario.self_training``: threshold 0.1, class cap 1.0). Then day ``b`` is streamed tick by tick (reset at each run) and the
ticks' decisions are compared with the adapted learner's on the same windows (the device's
:meth:`~deltacl.export.controller.Controller.features` of each run, equal to the offline
causal chain: ``tests/export/test_controller.py``). The tests check the same on small data
(``tests/export/test_device_adaptation.py``); this prints the numbers on real data::

    python -m deltacl.export.parity flexemg --pairs all     # flexemg subject 001 (3 days)
    python -m deltacl.export.parity synthetic               # the synthetic default, day d -> d + 1
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
from pathlib import Path
from typing import Callable, Dict, List

import torch

from deltacl.export.build import controller_from_checkpoint, load_controller, save_controller
from deltacl.learners import RFRLSC, RLSC
from deltacl.scenarios.adaptation import SelfTraining, self_train_day, self_training_step
from deltacl.scenarios.checkpoint import save_checkpoint
from deltacl.scenarios.experiences import DaySplits, Split
from deltacl.signal.chain import SignalChain
from deltacl.signal.normalize import MinMaxStats, min_max_apply, min_max_fit

#: The learners at the defaults of conf/learner/{rlsc,rf_rlsc}.yaml (seed 0).
LEARNERS: Dict[str, Callable[[], RLSC]] = {"rlsc": lambda: RLSC(lam=1.0), "rf_rlsc": lambda: RFRLSC(lam=0.01, gamma=0.5, n_features=500, seed=0)}


def load(dataset: str, root: str) -> tuple[list, SignalChain]:
    """``(recordings of one subject, causal chain)`` of ``flexemg`` (subject 001) or ``synthetic`` (the default)."""
    if dataset == "flexemg":
        from deltacl.data.flexemg import FlexEMGDataset

        return FlexEMGDataset(root=root, subjects=["001"]).load_subject("001"), SignalChain(mode="causal", band_high=450.0)
    from deltacl.data.synthetic import SyntheticDelta

    data = SyntheticDelta()
    return data.load_subject(data.subjects()[0]), SignalChain(mode="causal")


def day_pair(recordings, chain, days, name, a, b, dtype, threshold, class_cap, folder: Path) -> dict:
    """One ``a -> b`` comparison (module docstring); the numbers of one table row."""
    first = recordings[0]
    cal_a = days[a].windows.select(days[a].calibration_mask)
    minimum, _, scale = min_max_fit(cal_a.features)
    learner = LEARNERS[name]().fit(min_max_apply(cal_a.features, minimum, scale), cal_a.labels)
    meta = {"fs": first.fs, "powerline": first.powerline, "n_channels": first.n_channels, "class_names": list(first.class_names)}
    ckpt = folder / "S__0__incremental.pt"
    save_checkpoint(ckpt, learner, subject="S", stats=MinMaxStats.fit(cal_a.features), norm_source="calibration", chain=chain, signal_meta=meta)
    device = load_controller(save_controller(controller_from_checkpoint(ckpt, dtype=dtype), folder / "controller.pt"))

    windows = days[b].windows.features[days[b].calibration_mask]  # the day's calibration windows, labels unused
    device.renormalize(windows)
    minimum, _, scale = min_max_fit(windows)
    x = min_max_apply(windows, minimum, scale)
    index, labels = self_training_step(learner, x, threshold, class_cap)
    chosen, chosen_labels = device.pseudo_labels(windows, threshold, class_cap)
    added = device.self_train(windows, threshold, class_cap)
    cal_b = days[b].windows.select(days[b].calibration_mask)  # its labels only score the pseudo-labels
    self_train_day(learner, Split(x, cal_b.labels, cal_b.repetitions), SelfTraining(threshold, class_cap))

    raw: List[int] = []
    scores: List[torch.Tensor] = []
    runs = recordings[b].runs()
    for start, stop in runs:
        device.reset()
        for t in range(start, stop - device.hop + 1, device.hop):
            _, decision, s = device.step(recordings[b].emg[t : t + device.hop])
            if decision >= 0:
                raw.append(decision)
                scores.append(s)
    offline = min_max_apply(torch.cat([device.features(recordings[b].emg[s:e]) for s, e in runs]), minimum, scale)
    ticks = torch.stack(scores).double()[:, learner.classes]
    return {
        "learner": name, "days": f"{a}->{b}", "dtype": str(dtype).replace("torch.", ""), "windows": int(x.shape[0]), "added": int(added),
        "same selection": bool(torch.equal(chosen, index) and torch.equal(chosen_labels, labels)),
        "max |dW|": float((device.weights64[:, learner.classes] - learner.weights).abs().max()),
        "max |dR|": float((torch.triu(device.factor) - learner.factor).abs().max()),
        "ticks": len(raw), "same decisions": float((torch.tensor(raw) == learner.predict(offline)).double().mean()),
        "max |dscore|": float((ticks - learner.scores(offline)).abs().max()),
    }


def parity_rows(dataset: str, root: str, pairs: str, threshold: float, class_cap: float, learners=tuple(LEARNERS)) -> list[dict]:
    recordings, chain = load(dataset, root)
    n_classes = len(recordings[0].class_names)
    days = [DaySplits.from_windows(chain.features(r), 2, n_classes) for r in recordings]
    chosen = itertools.permutations(range(len(days)), 2) if pairs == "all" else ((d, d + 1) for d in range(len(days) - 1))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for (a, b), name, dtype in itertools.product(list(chosen), learners, (torch.float64, torch.float32)):
            rows.append(day_pair(recordings, chain, days, name, a, b, dtype, threshold, class_cap, Path(tmp)))
    return rows


def markdown(rows: list[dict]) -> str:
    def cell(key, v):
        if key == "same decisions":
            return f"{100 * v:.2f}%"
        return f"{v:.1e}" if isinstance(v, float) else str(v)

    head = list(rows[0])
    return "\n".join(["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(cell(k, r[k]) for k in head) + " |" for r in rows])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deltacl.export.parity", description=__doc__.splitlines()[0])
    parser.add_argument("dataset", choices=["flexemg", "synthetic"])
    parser.add_argument("--root", default="../shared/data/flexemg", help="the flexemg folder")
    parser.add_argument("--pairs", choices=["next", "all"], default="next", help="day d -> d + 1, or every ordered pair")
    parser.add_argument("--threshold", type=float, default=SelfTraining.threshold, help="the margin a window needs (default: scenario.self_training's)")
    parser.add_argument("--class-cap", type=float, default=SelfTraining.class_cap, help="each class's cap (default: scenario.self_training's)")
    args = parser.parse_args(argv)
    print(markdown(parity_rows(args.dataset, args.root, args.pairs, args.threshold, args.class_cap)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
