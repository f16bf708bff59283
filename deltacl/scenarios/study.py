"""A study built once from the config: every component made and every value checked, no data read.

:func:`build_study` turns a composed config (``conf/``) into a :class:`Study`, checking each
key in one place, before any data is read or generated: the scenario is there, no ``???``
value is left, scenario against dataset sizes, the normalization source, the export settings,
the signal chain (and its band edges when the dataset's rate is configured), the learner class
and its hyperparameters, the estimated memory, the model selection, the feature cache, the
thread policy (``threads:``, :mod:`deltacl.threads`). :meth:`Study.run` then, with the policy's
torch thread count (restored after), takes the run folder (one owner, the fingerprint of the
settings and of the recordings, the config record: :mod:`deltacl.scenarios.run_folder`), builds the dataset, runs every stream
(:func:`deltacl.scenarios.runner.run_study`), and exports controllers when configured.

Used by ``python -m deltacl`` (:func:`deltacl.app.run`), the benchmarks and the tests.

Example:
    >>> from hydra import compose, initialize_config_dir
    >>> from deltacl.app import config_dir
    >>> with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
    ...     cfg = compose(config_name="config", overrides=["+scenario=days", "learner=rlsc", "preprocessing.normalization=frozen"])
    >>> study = build_study(cfg)
    >>> study.learner_cls.name, study.norm_source, study.make_learner(lam=2.0).lam
    ('rlsc', <NormSource.FROZEN: 'frozen'>, 2.0)
    >>> cfg.preprocessing.normalization = "weekly"
    >>> build_study(cfg)
    Traceback (most recent call last):
    ...
    deltacl.errors.ConfigError: preprocessing.normalization: expected one of ['calibration', 'day', 'frozen'], got 'weekly'
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from hydra.errors import InstantiationException
from hydra.utils import get_class, instantiate
from omegaconf import DictConfig, OmegaConf

from deltacl.errors import ConfigError, DeltaclError
from deltacl.learners.base import Learner
from deltacl.loggers.base import Logger
from deltacl.scenarios.budget import CalibrationBudget
from deltacl.scenarios.days import DaysScenario
from deltacl.scenarios.experiences import NormSource
from deltacl.scenarios.prequential import check_learner
from deltacl.scenarios.run_folder import RunFolderLock, atomic_write_text, check_data_fingerprint, check_fingerprint, data_fingerprint
from deltacl.scenarios.runner import StudyConfig, run_study
from deltacl.signal.chain import SignalChain
from deltacl.threads import DEFAULT_THREADS, ThreadPolicy
from deltacl.signal.feature_cache import CacheStats, FeatureCache, cache_from_config


@dataclass(frozen=True)
class ExportSettings:
    """``export.*``: TorchScript controllers of one setting's checkpoints at the end of the run."""

    enabled: bool
    setting: str
    n_vote: int
    dtype: str
    fault_limit: float
    safe_gesture: int | str

    @classmethod
    def from_config(cls, node: DictConfig) -> "ExportSettings":
        """The values as configured (not coerced: :func:`build_study` checks them when enabled)."""
        return cls(bool(node.enabled), node.setting, node.n_vote, node.dtype, node.get("fault_limit"), node.get("safe_gesture"))


@dataclass(frozen=True)
class Study:
    """Everything a run needs, built and checked (see :func:`build_study`).

    Attributes:
        config: the composed config (its resolved form is the run folder's fingerprint and record).
        make_dataset: builds the dataset (called by :meth:`run`, never by :func:`build_study`).
        learner_cls: the learner class (``learner._target_``); ``base_params`` its configured
            constructor arguments; :meth:`make_learner` a fresh learner.
        make_logger: ``make_logger(run_dir=...)`` -> a :class:`~deltacl.loggers.base.Logger`.
        configured_rate: ``(fs, powerline)`` when the dataset config gives both (checked against
            the chain already), else ``None`` (read from the data, checked by :meth:`run`).
        threads: the torch thread count per hot path (``threads:``); :meth:`run` applies
            ``threads.count("default")`` around the whole run, the selection its ``selection``
            count around each search; ``filtering`` recordings are filtered at a time.
    """

    config: DictConfig
    make_dataset: Callable[[], Any]
    chain: SignalChain
    learner_cls: type[Learner]
    base_params: dict[str, Any]
    scenario: DaysScenario
    selection: Any
    make_logger: Callable[..., Logger]
    norm_source: NormSource
    seed: int
    progress: bool
    checkpoints: bool
    export: ExportSettings
    configured_rate: tuple[float, float] | None
    threads: ThreadPolicy = field(default_factory=ThreadPolicy)
    #: ``cache.*``: a :class:`~deltacl.signal.feature_cache.FeatureCache`, ``None`` when off
    feature_cache: FeatureCache | None = None

    def make_learner(self, **params: Any) -> Learner:
        """A fresh learner: the configured arguments, ``params`` (e.g. selected values) over them."""
        return self.learner_cls(**{**self.base_params, **params})

    def study_config(self) -> StudyConfig:
        """The runner's settings (:class:`~deltacl.scenarios.runner.StudyConfig`)."""
        return StudyConfig(
            learner_cls=self.learner_cls, norm_source=self.norm_source.value, seed=self.seed, progress=self.progress,
            checkpoints=self.checkpoints, selection=self.selection, base_params=dict(self.base_params),
            feature_cache=self.feature_cache, filter_workers=self.threads.count("filtering") or 1,
        )

    def run(self, run_dir: str | Path, on_accepted: Callable[[Path], None] | None = None, verbose: bool = True) -> dict:
        """Take the run folder, build the dataset, run the study; returns the summary.

        ``on_accepted(run_dir)`` runs once the folder accepted this run (the app writes Hydra's
        record there); ``verbose`` prints the per-day table and the run folder. Torch's thread
        count is the policy's ``default`` inside (restored on return: :mod:`deltacl.threads`).
        """
        run_dir = Path(run_dir)
        with self.threads.applied("default"), RunFolderLock(run_dir):  # one process per run folder; the kernel drops it if this one dies
            dataset = self._take(run_dir)
            if on_accepted is not None:
                on_accepted(run_dir)
            return self._run(run_dir, dataset, verbose)

    def _take(self, run_dir: Path):
        """Fingerprint of the settings, the dataset, fingerprint of its recordings, the checks
        that need the data's own rate, and ``config.yaml``; returns the dataset."""
        from deltacl.export.settings import check_export_against_data

        check_fingerprint(run_dir, OmegaConf.to_container(self.config, resolve=True))
        dataset = self.make_dataset()
        check_data_fingerprint(run_dir, data_fingerprint(getattr(dataset, "root", None)))  # same recordings as the results here
        if self.configured_rate is None:  # read from the data (the folder format): check before any filtering
            self.chain.check(float(dataset.fs), dataset.powerline)
        if self.export.enabled:  # what the controller needs of these recordings, before the study
            check_export_against_data(*self.chain.window_samples(float(dataset.fs)), self.export.safe_gesture, getattr(dataset, "class_names", None))
        atomic_write_text(run_dir / "config.yaml", OmegaConf.to_yaml(self.config, resolve=True))
        return dataset

    def _run(self, run_dir: Path, dataset, verbose: bool) -> dict:
        from deltacl.report.table import per_day_table

        logger = self.make_logger(run_dir=run_dir)
        if self.feature_cache is not None:
            self.feature_cache.stats = CacheStats()  # this run's hits and misses (a Study may run more than once)
        try:
            summary = run_study(dataset, self.chain, self.make_learner, self.scenario, run_dir, self.study_config(), logger)
        finally:
            logger.close()
        if self.feature_cache is not None:  # what the cache did in this run (hits, misses, seconds): the benchmarks read it
            atomic_write_text(run_dir / "feature_cache.json", json.dumps(dataclasses.asdict(self.feature_cache.stats), sort_keys=True))
        if verbose:
            print(per_day_table(summary))
            print(CacheStats().line(None) if self.feature_cache is None else self.feature_cache.stats.line(self.feature_cache.folder))
        if self.export.enabled:
            export_controllers(run_dir, self.export)
        if verbose:
            print(f"\nrun folder: {run_dir}")
        return summary


def build_study(cfg: DictConfig) -> Study:
    """Build and check every component of ``cfg`` (one place per key); reads no data."""
    from deltacl.export.settings import check_export_settings
    from deltacl.learners import RLSC
    from deltacl.learners.memory import check_memory

    if "scenario" not in cfg or cfg.scenario is None:
        from deltacl.app import available

        raise ConfigError("scenario", f"a scenario: add +scenario=<name> (or +experiment=<name>), one of {available('scenario')}")
    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:  # a ``???`` value: checked here, not when the component is built mid-run
        raise ConfigError(missing[0], f"a value (it is required: add {missing[0]}=... to the command line)", "???")
    check_scenario_against_dataset(cfg)
    norm_source = NormSource.parse(cfg.preprocessing.get("normalization", "calibration"))
    export = ExportSettings.from_config(cfg.export)
    if export.enabled and not cfg.checkpoints:
        raise ConfigError("export.enabled", "checkpoints=true (the controller is built from the stream checkpoints)", True)
    scenario = build("scenario", cfg.scenario)
    if export.enabled:
        check_export_settings(export.setting, export.n_vote, export.dtype, scenario.settings, export.fault_limit, export.safe_gesture)
    chain = build("preprocessing.chain", cfg.preprocessing.chain)
    selection = None if cfg.selection.name == "none" else build("selection", cfg.selection)
    threads = ThreadPolicy.from_config(cfg.get("threads", DEFAULT_THREADS))  # older composed configs lack the key
    if selection is not None and selection.threads is None:  # a number in selection.threads overrides the policy
        selection.threads = threads.count("selection")
    learner_cls = learner_class(cfg.learner)
    check_learner(learner_cls, scenario.settings)  # prequential: learn_one affordable per window
    params = base_params(cfg.learner)
    learner = construct("learner", cfg.learner.get("_target_"), lambda: learner_cls(**params))  # its constructor checks the values
    if export.enabled and not issubclass(learner_cls, RLSC):
        raise ConfigError("export.enabled", "an RLSC-family learner (learner=rlsc or rf_rlsc: the controller updates on the device)", learner_cls.name)
    check_memory(learner, *expected_sizes(cfg, scenario))  # again with the data's sizes in run_study
    if selection is not None:  # grid values, fold rule, the largest grid point's memory
        selection.check(learner_cls, params, *expected_sizes(cfg, scenario), calibration_repetitions=scenario.calibration_repetitions)
    fs, powerline = cfg.dataset.get("fs"), cfg.dataset.get("powerline")
    if fs is not None and powerline is not None:  # datasets whose rate is configured up front
        chain.check(float(fs), float(powerline))  # raises on impossible band edges or windows
    make_logger = build("logger", cfg.logger)
    feature_cache = cache_from_config(cfg)  # cache.features, cache.dir, cache.max_gb
    return Study(
        config=cfg,
        make_dataset=lambda: build("dataset", cfg.dataset),
        chain=chain,
        learner_cls=learner_cls,
        base_params=params,
        scenario=scenario,
        selection=selection,
        make_logger=make_logger,
        norm_source=norm_source,
        seed=int(cfg.seed),
        progress=bool(cfg.progress),
        checkpoints=bool(cfg.checkpoints),
        export=export,
        configured_rate=None if fs is None or powerline is None else (float(fs), float(powerline)),
        threads=threads,
        feature_cache=feature_cache,
    )


def learner_class(node: DictConfig) -> type[Learner]:
    """The class ``learner._target_`` names; refused unless it is a :class:`Learner`."""
    target = node.get("_target_")
    try:
        cls = get_class(str(target))
    except (ImportError, ValueError) as exc:
        raise ConfigError("learner._target_", "an importable Learner class", f"{target} ({exc})") from None
    if not (isinstance(cls, type) and issubclass(cls, Learner)):
        raise ConfigError("learner._target_", "a subclass of deltacl.learners.base.Learner", target)
    return cls


def construct(group: str, target: object, make: Callable[[], Any]) -> Any:
    """``make()``; a ``ValueError`` / ``TypeError`` (e.g. an unknown key) becomes an error naming the config group."""
    try:
        return make()
    except DeltaclError:
        raise
    except (ValueError, TypeError) as exc:
        raise DeltaclError(f"{group} ({target}): {exc}") from None


def build(group: str, node: DictConfig):
    """``instantiate(node)``; a component's refusal becomes an error naming the config group."""
    try:
        return instantiate(node)
    except InstantiationException as exc:
        cause = exc.__cause__ or exc
        if isinstance(cause, DeltaclError):
            raise cause from None
        if isinstance(cause, (ValueError, TypeError)):
            raise DeltaclError(f"{group} ({node.get('_target_')}): {cause}") from None
        raise


def base_params(learner_cfg: DictConfig) -> dict:
    """The learner config as constructor arguments (Hydra's ``_target_`` & co. dropped)."""
    params = OmegaConf.to_container(learner_cfg, resolve=True)
    return {k: v for k, v in params.items() if not (k.startswith("_") and k.endswith("_"))}


def expected_sizes(cfg: DictConfig, scenario) -> tuple[int, int]:
    """``(n_inputs, n_train)`` the learner will see, from the config before any data: the
    channels (one RMS feature each) and the calibration windows of every day (``joint``
    re-fits on all of them). Keys a dataset config does not give take DELTA's values
    (64 channels, 7 classes, 6 days, 2 s repetitions); run_study checks again with the
    data's own sizes."""
    data, chain = cfg.dataset, cfg.preprocessing.chain

    def number(key: str, default: float) -> float:
        value = data.get(key)
        return value if isinstance(value, (int, float)) and not isinstance(value, bool) else default

    repetition_ms = 1000.0 * float(number("repetition_s", 2.0))
    window_ms, hop_ms = float(chain.get("window_ms", 200.0)), float(chain.get("hop_ms", 50.0))
    per_repetition = max(1, math.floor((repetition_ms - window_ms) / hop_ms) + 1) if hop_ms > 0 else 1
    n_train = int(number("n_classes", 7)) * scenario.budget.train_repetitions(int(number("n_days", 6))) * per_repetition
    return int(number("n_channels", 64)), n_train


def check_scenario_against_dataset(cfg: DictConfig) -> None:
    """Scenario values that no data can satisfy, caught before the data are read or generated."""
    from deltacl.scenarios.days import SETTINGS

    settings = cfg.scenario.get("settings")
    if isinstance(settings, str):
        raise ConfigError("scenario.settings", f"a list drawn from {list(SETTINGS)}, e.g. scenario.settings=[batch,incremental]", settings)
    calibration, repetitions = cfg.scenario.get("calibration_repetitions"), cfg.dataset.get("n_repetitions")
    largest = CalibrationBudget.parse(calibration).test_from if calibration is not None else None  # int or {first, later}
    if largest is not None and isinstance(repetitions, int) and repetitions <= largest:
        raise ConfigError(
            "scenario.calibration_repetitions",
            f"fewer than dataset.n_repetitions = {repetitions} (each class needs {largest} calibration and at least one test repetition)",
            OmegaConf.to_container(calibration) if OmegaConf.is_config(calibration) else calibration,
        )
    orders, n_days = cfg.scenario.get("orders"), cfg.dataset.get("n_days")
    if orders is not None and not isinstance(orders, str) and isinstance(n_days, int):
        from deltacl.scenarios.days import explicit_orders

        for order in explicit_orders(orders):
            if len(order) != n_days:
                raise ConfigError("scenario.orders", f"permutations of the dataset.n_days = {n_days} days 0..{n_days - 1}", list(order))


def export_controllers(run_dir: Path, export_cfg: ExportSettings) -> list[Path]:
    """Write a TorchScript controller for every checkpoint of the configured setting."""
    import warnings

    import torch

    from deltacl.export.build import controller_from_checkpoint, save_controller
    from deltacl.scenarios.checkpoint import checkpoints_of

    written = []
    for ckpt in checkpoints_of(run_dir, export_cfg.setting):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r".*torch\.jit.*deprecated")
            controller = controller_from_checkpoint(
                ckpt, n_vote=int(export_cfg.n_vote), dtype=getattr(torch, export_cfg.dtype),
                fault_limit=float(export_cfg.fault_limit), safe_gesture=export_cfg.safe_gesture,
            )
            written.append(save_controller(controller, run_dir / "controllers" / ckpt.name, ckpt))
    print(f"exported {len(written)} controller(s) to {run_dir / 'controllers'}")
    return written
