"""Run a study: dataset -> signal chain -> experiences -> learner streams -> results.

Writes into the run folder: ``parts/`` and ``results.csv`` (tidy rows, see
:mod:`deltacl.scenarios.store`), ``prequential/`` (per-window curves of that setting,
:mod:`deltacl.scenarios.prequential`), ``summary.json``, ``checkpoints/`` (per unit, the final
model of its first order, plain tensors), and TensorBoard events. Units already in ``parts/`` are skipped, so
re-running the same command in the same folder resumes an interrupted run.

Its components come built and checked from :func:`deltacl.scenarios.study.build_study`
(``Study.run`` calls :func:`run_study`); rows are :class:`~deltacl.scenarios.store.ResultRow`,
the per-setting metrics :func:`deltacl.metrics.summarize`.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import torch
from tqdm import tqdm

from deltacl.data import Dataset
from deltacl.data.recording import Recording
from deltacl.errors import DataFormatError
from deltacl.learners.base import Learner
from deltacl.learners.memory import check_memory
from deltacl.loggers.base import Logger
from deltacl.metrics.summary import summarize
from deltacl.scenarios import checkpoint
from deltacl.scenarios.adaptation import norm_source_for
from deltacl.scenarios.budget import repetition_seconds
from deltacl.scenarios.days import DaysScenario, TestFeatures, order_name
from deltacl.scenarios.experiences import DaySplits, Experience, experiences_for_order
from deltacl.scenarios.prequential import curve_path, curves_csv
from deltacl.scenarios.run_folder import RunFolderLock, atomic_torch_save, atomic_write_text, ensure_folder, remove_stale_temps
from deltacl.scenarios.store import ResultRow, ResultStore, StreamFacts, UnitKey, order_groups
from deltacl.signal.chain import SignalChain
from deltacl.signal.feature_cache import subject_features


@dataclass
class StudyConfig:
    """What a study needs besides its components."""

    #: the :class:`~deltacl.learners.base.Learner` class ``make_learner`` builds (selection
    #: and the M study ask it); its ``name`` labels rows and file names
    learner_cls: type[Learner]
    #: a :class:`~deltacl.scenarios.experiences.NormSource` value, as plain text (it goes into
    #: rows and checkpoints); checked by :func:`~deltacl.scenarios.study.build_study`
    norm_source: str = "calibration"
    seed: int = 0
    progress: bool = True
    checkpoints: bool = True
    #: a :class:`deltacl.selection.ModelSelection` (``None``: the learner config's values) and
    #: the learner's configured constructor arguments it starts from
    selection: Any = None
    base_params: dict = field(default_factory=dict)
    #: a :class:`~deltacl.signal.feature_cache.FeatureCache` (``None``: filter every recording)
    feature_cache: Any = None
    #: recordings filtered at a time (``threads.filtering``: :meth:`~deltacl.signal.chain.SignalChain.features_of`)
    filter_workers: int = 1

    @property
    def learner_name(self) -> str:
        """``learner_cls.name``, for result rows and file names."""
        return self.learner_cls.name


def check_days_consistent(recordings: list[Recording]) -> None:
    """All days of a subject must share fs, powerline, channel count and class names."""
    if not recordings:
        raise DataFormatError("<dataset>", "days", "at least one day per subject", "none")
    first = recordings[0]
    for rec in recordings[1:]:
        for field, a, b in (
            ("fs", first.fs, rec.fs),
            ("powerline", first.powerline, rec.powerline),
            ("channels", first.n_channels, rec.n_channels),
            ("class_names", first.class_names, rec.class_names),
        ):
            if a != b:
                raise DataFormatError(rec.source, field, f"the same value on every day of subject {rec.subject} ({first.source}: {a})", b)


def run_study(
    dataset: Dataset,
    chain: SignalChain,
    make_learner: Callable[..., Learner],
    scenario: DaysScenario,
    run_dir: str | Path,
    config: StudyConfig,
    logger: Logger | None = None,
) -> dict:
    """Run every subject x order x setting; returns the summary (also in ``summary.json``).

    ``make_learner(**params)`` builds a fresh learner; with ``config.selection`` the params are
    the values selected on the first day of each order group (once per subject and first day).
    Every source of randomness is a seeded component (the data, the learner's ``seed``): the
    study sets no global random state.
    """
    run_dir = Path(run_dir)
    with RunFolderLock(run_dir):  # a second process in this folder refuses, naming this one's pid
        return _run_study(dataset, chain, make_learner, scenario, run_dir, config, logger)


def _run_study(dataset, chain, make_learner, scenario, run_dir: Path, config: StudyConfig, logger) -> dict:
    store = ResultStore(run_dir)
    for folder in ("checkpoints", "kpca", "selection", "timings", "prequential"):
        remove_stale_temps(run_dir / folder)
    ckpt_dir = run_dir / "checkpoints"
    subjects = dataset.subjects()
    started = time.perf_counter()
    bar = tqdm(total=None, desc="days study", unit="stream", disable=not config.progress)
    for subject in subjects:
        loaded = subject_features(dataset, subject, chain, config.feature_cache, config.filter_workers)  # days from the feature cache, or loaded
        recordings = loaded.infos
        check_days_consistent(recordings)
        n_classes = recordings[0].n_classes
        groups = order_groups(scenario.orders_for(len(recordings)))
        budget = scenario.budget  # one unit per later calibration budget (an int budget: one)
        units = [(group, setting, later) for group in groups for later in budget.later for setting in scenario.settings]
        pending = [(g, s, j) for g, s, j in units if not store.done(UnitKey(subject, g.name, s, config.learner_name, budget.unit_tag(j)))]
        bar.total = (bar.total or 0) + len(units)
        bar.update(len(units) - len(pending))
        if not pending:
            continue
        windows = list(loaded.windows())
        test_from = None if budget.scalar else budget.test_from  # every budget's test split: from the largest budget on
        splits = {k: [DaySplits.from_windows(w, k, n_classes, test_from) for w in windows] for k in budget.values}
        days = splits[budget.first]
        # the config-based estimate (app.py) again, with this subject's sizes (joint fits every calibration split)
        check_memory(make_learner(), int(days[0].windows.features.shape[1]), sum(int(d.calibration_mask.sum()) for d in splits[budget.values[-1]]))
        signal_meta = {
            "fs": recordings[0].fs,
            "powerline": recordings[0].powerline,
            "n_channels": recordings[0].n_channels,
            "class_names": list(recordings[0].class_names),
        }
        del loaded, recordings, windows
        save_projection_sample(run_dir / "kpca" / f"{subject}.pt", days, config.norm_source, signal_meta["class_names"])
        window_ms, hop_ms = chain.effective_ms(signal_meta["fs"])  # as used: rounded to whole samples at this fs when configured
        facts = StreamFacts(subject, config.learner_name, n_classes, str(config.norm_source), chain.mode, window_ms, hop_ms, config.seed)
        seconds = repetition_seconds([d.windows.labels for d in days], [d.windows.repetitions for d in days], window_ms, hop_ms)
        group_inputs: dict[tuple[str, int, str], tuple[dict, TestFeatures]] = {}  # normalized once per group, budget and source, shared by its settings
        for group, setting, later in pending:
            bar.set_postfix_str(f"{subject} {setting} {group.name}" + (f" later={later}" if not budget.scalar else ""))
            source = norm_source_for(setting, config.norm_source)  # the label-free settings: each day's own calibration statistics
            key = (group.name, later, source)
            if key not in group_inputs:  # keep only this group's inputs (one per budget and normalization source)
                group_inputs = {k: v for k, v in group_inputs.items() if k[0] == group.name}
                group_inputs[key] = ({exp.day: exp for exp in experiences_for_order(days, group.orders[0], source, splits[later])}, TestFeatures())
            experiences, features = group_inputs[key]
            unit_facts = dataclasses.replace(facts, norm_source=str(source), later_repetitions=later, labelled_s_per_day=later * n_classes * seconds)
            first_day = group.orders[0][0]
            params = {}
            if config.selection is not None:
                params, _ = select_hyperparameters(run_dir / "selection", subject, first_day, experiences[first_day], config, logger)
            results = scenario.run_orders(experiences, group.orders, setting, lambda: make_learner(**params), unit_facts, features)
            first, order = results[0], group.orders[0]
            unit = UnitKey(subject, group.name, setting, config.learner_name, budget.unit_tag(later))
            atomic_write_text(timings_path(run_dir, unit), json.dumps({"setting": setting, **first.timings}, sort_keys=True))
            if setting == "prequential":  # the per-window curves, before the part (which marks the unit done)
                atomic_write_text(curve_path(run_dir, unit.filename()), curves_csv(scenario.prequential, first.streamed, subject, config.learner_name))
            if config.checkpoints:  # one per group: the first order's final model
                last = experiences[order[-1]]
                checkpoint.save_checkpoint(
                    ckpt_dir / checkpoint.checkpoint_name(subject, order_name(order), setting, unit.budget), first.learner,
                    subject=last.subject, stats=last.stats, norm_source=str(source), chain=chain, signal_meta=signal_meta,
                )
            # the part marks the unit done: written last, so a kill never leaves a done unit without its checkpoint
            store.write(unit, [row for r in results for row in r.rows])
            if logger is not None:
                logger.log_stream(config.learner_name, setting, subject, order_name(order), first.matrix, list(order))
            bar.update(1)
    bar.close()
    _, rows = store.consolidate_and_rows()
    hparams = hyperparameters_from_rows(rows)
    summary = run_summary(rows, config, chain, scenario, hparams, stored_timings(run_dir, store), time.perf_counter() - started)
    summary["quarantined_parts"] = [str(path) for path, _ in store.quarantined]  # corrupt parts found and recomputed
    summary["selection"] = {"config": None if config.selection is None else config.selection.describe(), "chosen": selected_from_files(run_dir / "selection")}
    atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=2, sort_keys=True))
    if logger is not None:
        metrics = {f"{s}/average_accuracy": v["average_accuracy"] for s, v in summary["settings"].items()}
        metrics.update({f"{s}/backward_transfer": v["backward_transfer"] for s, v in summary["settings"].items()})
        metrics.update({f"{s}/forward_transfer": v["forward_transfer"] for s, v in summary["settings"].items()})
        logger.log_hparams({"learner": config.learner_name, **{k: v for k, v in hparams.items() if not isinstance(v, list)}, "norm_source": config.norm_source, "filter_mode": chain.mode}, metrics)
    return summary


def select_hyperparameters(folder: Path, subject: str, first_day: int, first: Experience, config: StudyConfig, logger) -> tuple[dict, dict]:
    """Select on the first day's calibration split, or reuse a selection stored by an earlier run.

    Writes ``<folder>/<subject>__day<d>__<learner>.csv`` (every grid point and fold),
    ``.json`` (the choice) and, for a class with ``supports_m_study`` (RF-RLSC) and an M study
    configured, ``__m_study.csv``.
    """
    stem = f"{subject}__day{first_day}__{config.learner_name}"
    chosen_file = folder / f"{stem}.json"
    if chosen_file.is_file():
        record = read_stored_selection(chosen_file)
        if record is not None:
            return record["chosen"], record
    ensure_folder(folder)
    cal = first.calibration
    result = config.selection.select(config.learner_cls, config.base_params, cal.x, cal.y, cal.repetitions)
    if result.rows:
        result.to_csv(folder / f"{stem}.csv")
    record = {
        "subject": subject,
        "first_day": first_day,
        "learner": config.learner_name,
        "chosen": result.chosen,
        "score": None if result.best is None else result.best.score,
        "mean": None if result.best is None else result.best.mean,
        "std": None if result.best is None else result.best.std,
        "method": result.method,
        "grid_points": len(result.rows),
        "folds": result.n_folds,
        # what the folds and the tie rule actually were (fewer folds / a smaller gap on short data)
        "fold_rule": result.extra.get("fold_rule"),
        "gap": result.extra.get("gap"),
        "fold_note": result.extra.get("fold_note", ""),
        "tie_break": result.extra.get("tie_break"),
        "tied": result.n_tied,
        "skipped_points": sum(1 for r in result.rows if r.note),
        "elapsed_s": result.elapsed_s,
    }
    if config.learner_cls.supports_m_study and config.selection.m_study_n_features:
        study = config.selection.m_study(config.learner_cls, {**config.base_params, **result.params}, cal.x, cal.y, cal.repetitions, lam=result.params.get("lam"), gamma=result.params.get("gamma"))
        rows = study.to_rows()
        import csv

        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        atomic_write_text(folder / f"{stem}__m_study.csv", buffer.getvalue())
    if logger is not None:
        logger.log_selection(f"{config.learner_name}/{subject}/day{first_day}", result)
    atomic_write_text(chosen_file, json.dumps(record, indent=2, sort_keys=True))
    return record["chosen"], record


def timings_path(run_dir: Path, unit: UnitKey) -> Path:
    """``timings/<part name>.json``: the fit / update / predict times of one unit, written just
    before its part, so a resumed or repeated run reports the time of every unit, not only of
    the units it computed itself."""
    return run_dir / "timings" / (unit.filename().removesuffix(".csv") + ".json")


def stored_timings(run_dir: Path, store: ResultStore) -> dict[str, dict[str, float]]:
    """Per setting, the sum of the stored timings of every unit whose part exists."""
    totals: dict[str, dict[str, float]] = defaultdict(dict)
    for part in sorted(store.parts.glob("*.csv")):
        path = run_dir / "timings" / (part.stem + ".json")
        try:
            record = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):  # a part of a unit computed before timings were stored per unit
            continue
        setting = record.pop("setting")
        for key, value in record.items():
            totals[setting][key] = totals[setting].get(key, 0) + value
    return dict(totals)


def hyperparameters_from_rows(rows: list[ResultRow]) -> dict:
    """The hyperparameters the rows were computed with (their ``hyperparameters`` column).

    One value per key when every stream used the same; with model selection (values per
    subject and first day) a key whose values differ maps to the sorted list of its values.

    >>> from types import SimpleNamespace as Row
    >>> hyperparameters_from_rows([Row(hyperparameters='{"lam": 1.0, "seed": 0}'), Row(hyperparameters='{"lam": 0.1, "seed": 0}')])
    {'lam': [0.1, 1.0], 'seed': 0}
    """
    values: dict[str, set] = defaultdict(set)
    for text in {row.hyperparameters for row in rows}:
        for key, value in json.loads(text).items():
            values[key].add(json.dumps(value, sort_keys=True))
    out = {}
    for key, seen in sorted(values.items()):
        decoded = sorted((json.loads(v) for v in seen), key=lambda v: (str(type(v)), v) if isinstance(v, (int, float, str)) else (str(type(v)), json.dumps(v)))
        out[key] = decoded[0] if len(decoded) == 1 else decoded
    return out


def read_stored_selection(path: Path) -> dict | None:
    """The selection an earlier run stored, or ``None`` after moving a damaged one to
    ``selection/corrupt/`` with a warning (the selection is then made again, like a corrupt part)."""
    import warnings

    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        if isinstance(record, dict) and isinstance(record.get("chosen"), dict):
            return record
        problem = "no 'chosen' mapping"
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        problem = f"unreadable ({type(exc).__name__}: {exc})"
    corrupt = ensure_folder(path.parent / "corrupt")
    target = corrupt / path.name
    os.replace(path, target)
    warnings.warn(f"{path}: stored selection {problem}; moved to {target} and selecting again", stacklevel=2)
    return None


def selected_from_files(folder: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))] if folder.is_dir() else []


def save_projection_sample(path: Path, days: list[DaySplits], norm_source: str, class_names: list[str], per_day: int = 400) -> None:
    """Normalized windows of every day (an even subsample), for the report's kernel-PCA panels."""
    if path.is_file():
        return
    chronological = {e.day: e for e in experiences_for_order(days, tuple(range(len(days))), norm_source)}
    xs, ys, ds = [], [], []
    for day, exp in sorted(chronological.items()):
        x = torch.cat([exp.calibration.x, exp.test.x])
        y = torch.cat([exp.calibration.y, exp.test.y])
        keep = torch.linspace(0, x.shape[0] - 1, min(per_day, x.shape[0])).round().long()
        xs.append(x[keep].float())
        ys.append(y[keep])
        ds.append(torch.full((keep.numel(),), day, dtype=torch.int64))
    atomic_torch_save({"features": torch.cat(xs), "labels": torch.cat(ys), "days": torch.cat(ds), "norm_source": norm_source, "class_names": list(class_names)}, path)


def budget_summaries(rows: list[ResultRow], scenario: DaysScenario) -> dict:
    """``settings``: the metrics of every setting (an int budget: every row; a budget axis: the
    rows of the largest later budget), and for a budget axis ``settings_by_later``: later budget
    (text) -> the metrics of its rows."""
    budget = scenario.budget
    if budget.scalar:
        return {"settings": summarize(rows, scenario.settings)}
    by_later = {str(j): summarize([r for r in rows if r.later_repetitions == j], scenario.settings) for j in budget.later}
    return {"settings": by_later[str(max(budget.later))], "settings_by_later": by_later}


def run_summary(rows: list[ResultRow], config: StudyConfig, chain: SignalChain, scenario: DaysScenario, hparams: dict, timings: dict, elapsed: float) -> dict:
    """The metrics of every setting (:func:`deltacl.metrics.summarize`) with the run's facts."""
    return {
        "learner": config.learner_name,
        "hyperparameters": hparams,
        "norm_source": config.norm_source,
        "preprocessing": chain.describe(),
        "calibration_repetitions": scenario.budget.describe(),
        "test_split": f"repetitions after the first {scenario.budget.test_from} of each class, identical for every setting" + ("" if scenario.budget.scalar else " and budget"),
        "seed": config.seed,
        **budget_summaries(rows, scenario),
        "timings": {k: dict(v) for k, v in timings.items()},
        "elapsed_s": elapsed,
        "rows": len(rows),
    }

