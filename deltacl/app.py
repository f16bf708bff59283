"""``python -m deltacl +scenario=days``: the Hydra application.

Config groups (``conf/``): ``dataset``, ``preprocessing``, ``learner``, ``selection``,
``logger``, and ``scenario`` (not in the defaults: add it with ``+scenario=days``).
Everything is instantiated and checked before any data is read, so a bad setting fails in
a second with the key at fault: every component's values, the export settings, the learner's
estimated memory, and the run folder itself (free of another process, writable, and holding no
results of other settings: see :mod:`deltacl.scenarios.run_folder`).
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from hydra.utils import get_class, instantiate
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from deltacl.errors import ConfigError, DeltaclError


def config_dir() -> Path:
    """The Hydra config folder: ``deltacl.conf`` when installed, else ``<repo>/conf``."""
    try:
        from importlib.resources import files

        path = Path(str(files("deltacl.conf")))
        if (path / "config.yaml").is_file():
            return path
    except ModuleNotFoundError:
        pass
    return Path(__file__).resolve().parent.parent / "conf"


def available(group: str) -> list[str]:
    return sorted(p.stem for p in (config_dir() / group).glob("*.yaml"))


def run(cfg: DictConfig, run_dir: Path) -> dict:
    """Instantiate, validate and run the configured study; returns the summary."""
    from deltacl.export.settings import check_export_against_data, check_export_settings
    from deltacl.learners import RLSC
    from deltacl.learners.memory import check_memory
    from deltacl.scenarios.run_folder import RunFolderLock, atomic_write_text, check_data_fingerprint, check_fingerprint, data_fingerprint
    from deltacl.signal.normalize import NORM_SOURCES

    if "scenario" not in cfg or cfg.scenario is None:
        raise ConfigError("scenario", f"a scenario: add +scenario=<name>, one of {available('scenario')}")
    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:  # a ``???`` value: checked here, not when the component is built mid-run
        raise ConfigError(missing[0], f"a value (it is required: add {missing[0]}=... to the command line)", "???")
    check_scenario_against_dataset(cfg)
    norm_source = cfg.preprocessing.get("normalization", "calibration")
    if norm_source not in NORM_SOURCES:
        raise ConfigError("preprocessing.normalization", f"one of {list(NORM_SOURCES)}", norm_source)
    if cfg.export.enabled and not cfg.checkpoints:
        raise ConfigError("export.enabled", "checkpoints=true (the controller is built from the stream checkpoints)", True)
    scenario = build("scenario", cfg.scenario)
    if cfg.export.enabled:
        check_export_settings(cfg.export.setting, cfg.export.n_vote, cfg.export.dtype, scenario.settings, cfg.export.get("fault_limit"), cfg.export.get("safe_gesture"))
    chain = build("preprocessing.chain", cfg.preprocessing.chain)
    make_learner = lambda **params: instantiate(cfg.learner, **params)  # noqa: E731 - a fresh learner per stream
    selection = None if cfg.selection.name == "none" else build("selection", cfg.selection)
    learner = build("learner", cfg.learner)  # constructing one validates its hyperparameters
    learner_cls = get_class(cfg.learner._target_)
    if cfg.export.enabled and not isinstance(learner, RLSC):
        raise ConfigError("export.enabled", "an RLSC-family learner (learner=rlsc or rf_rlsc: the controller updates on the device)", learner_cls.name)
    check_memory(learner, *expected_sizes(cfg, scenario))  # again with the data's sizes in run_study
    if selection is not None:  # grid values, fold rule, the largest grid point's memory
        selection.check(learner_cls, base_params(cfg.learner), *expected_sizes(cfg, scenario), calibration_repetitions=scenario.calibration_repetitions)
    fs, powerline = cfg.dataset.get("fs"), cfg.dataset.get("powerline")
    if fs is not None and powerline is not None:  # datasets whose rate is configured up front
        chain.check(float(fs), float(powerline))  # raises on impossible band edges or windows
    with RunFolderLock(run_dir):  # one process per run folder; the kernel drops it if this one dies
        check_fingerprint(run_dir, OmegaConf.to_container(cfg, resolve=True))
        dataset = build("dataset", cfg.dataset)
        check_data_fingerprint(run_dir, data_fingerprint(getattr(dataset, "root", None)))  # same recordings as the results here
        if fs is None or powerline is None:  # read from the data (the folder format): check before any filtering
            chain.check(float(dataset.fs), dataset.powerline)
        if cfg.export.enabled:  # what the controller needs of these recordings, before the study
            check_export_against_data(*chain.window_samples(float(dataset.fs)), cfg.export.get("safe_gesture"), getattr(dataset, "class_names", None))
        atomic_write_text(run_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
        write_hydra_record(run_dir, cfg)
        return _run(cfg, run_dir, dataset, chain, make_learner, scenario, selection, learner_cls, norm_source)


def _run(cfg, run_dir, dataset, chain, make_learner, scenario, selection, learner_cls, norm_source) -> dict:
    """The study itself, once everything is checked and the run folder is this process's."""
    from deltacl.loggers.tensorboard import TensorBoardLogger
    from deltacl.report.table import per_day_table
    from deltacl.scenarios.runner import StudyConfig, run_study

    logger = TensorBoardLogger(run_dir, enabled=bool(cfg.logger.enabled))
    try:
        summary = run_study(
            dataset,
            chain,
            make_learner,
            scenario,
            run_dir,
            StudyConfig(
                learner_cls=learner_cls,
                norm_source=norm_source,
                seed=int(cfg.seed),
                progress=bool(cfg.progress),
                checkpoints=bool(cfg.checkpoints),
                selection=selection,
                base_params=base_params(cfg.learner),
            ),
            logger,
        )
    finally:
        logger.close()
    print(per_day_table(summary))
    if cfg.export.enabled:
        export_controllers(run_dir, cfg.export)
    print(f"\nrun folder: {run_dir}")
    return summary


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


def write_hydra_record(run_dir: Path, cfg: DictConfig) -> None:
    """Hydra's record of the run (``.hydra/config.yaml``, ``overrides.yaml``, ``hydra.yaml``),
    written only once the run folder accepted this run (``hydra.output_subdir: null`` keeps
    Hydra from writing it first, so a refused re-run cannot overwrite the record of the results)."""
    from deltacl.scenarios.run_folder import atomic_write_text, ensure_folder

    try:
        hydra_cfg = HydraConfig.get()
    except ValueError:  # called outside a Hydra app (tests, the API)
        return
    folder = ensure_folder(run_dir / ".hydra")
    atomic_write_text(folder / "config.yaml", OmegaConf.to_yaml(cfg))
    atomic_write_text(folder / "overrides.yaml", OmegaConf.to_yaml(hydra_cfg.overrides.task))
    atomic_write_text(folder / "hydra.yaml", OmegaConf.to_yaml(OmegaConf.create({"hydra": OmegaConf.to_container(hydra_cfg, resolve=False)})))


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
    n_train = int(number("n_classes", 7)) * scenario.calibration_repetitions * per_repetition * int(number("n_days", 6))
    return int(number("n_channels", 64)), n_train


def check_scenario_against_dataset(cfg: DictConfig) -> None:
    """Scenario values that no data can satisfy, caught before the data are read or generated."""
    from deltacl.scenarios.days import SETTINGS

    settings = cfg.scenario.get("settings")
    if isinstance(settings, str):
        raise ConfigError("scenario.settings", f"a list drawn from {list(SETTINGS)}, e.g. scenario.settings=[batch,incremental]", settings)
    calibration, repetitions = cfg.scenario.get("calibration_repetitions"), cfg.dataset.get("n_repetitions")
    if isinstance(calibration, int) and isinstance(repetitions, int) and repetitions <= calibration:
        raise ConfigError(
            "scenario.calibration_repetitions",
            f"fewer than dataset.n_repetitions = {repetitions} (each class needs {calibration} calibration and at least one test repetition)",
            calibration,
        )
    orders, n_days = cfg.scenario.get("orders"), cfg.dataset.get("n_days")
    if orders is not None and not isinstance(orders, str) and isinstance(n_days, int):
        from deltacl.scenarios.days import explicit_orders

        for order in explicit_orders(orders):
            if len(order) != n_days:
                raise ConfigError("scenario.orders", f"permutations of the dataset.n_days = {n_days} days 0..{n_days - 1}", list(order))


def export_controllers(run_dir: Path, export_cfg: DictConfig) -> list[Path]:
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


def base_params(learner_cfg: DictConfig) -> dict:
    """The learner config as constructor arguments (Hydra's ``_target_`` & co. dropped)."""
    params = OmegaConf.to_container(learner_cfg, resolve=True)
    return {k: v for k, v in params.items() if not (k.startswith("_") and k.endswith("_"))}


def run_reporting(cfg: DictConfig, run_dir: Path) -> int:
    """:func:`run`, with every refusal as one ``deltacl: error:`` line on stderr: returns 0 or 2.

    Anything else (a bug) propagates with its traceback.
    """
    try:
        run(cfg, run_dir)
    except OSError as exc:  # a write deltacl did not wrap itself: still one line naming the path
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"deltacl: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except DeltaclError as exc:
        print(f"deltacl: error: {exc}", file=sys.stderr)
        return 2
    except InstantiationException as exc:  # a component refused its config values
        cause = exc.__cause__ or exc
        if isinstance(cause, DeltaclError | ValueError | TypeError):
            print(f"deltacl: error: {cause}", file=sys.stderr)
            return 2
        raise
    except OmegaConfBaseException as exc:  # e.g. a bad interpolation: a config error, not a crash
        print(f"deltacl: error: {exc}", file=sys.stderr)
        return 2
    return 0


#: jobs of a multirun sweep that this process ran and that were refused (their error lines
#: are printed and kept in ``<job folder>/error.txt``); the sweep exits 2 after all of them
FAILED_JOBS: list[str] = []


def _main(cfg: DictConfig) -> None:
    from hydra.types import RunMode

    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    if hydra_cfg.mode != RunMode.MULTIRUN:
        status = run_reporting(cfg, run_dir)
        if status:
            sys.exit(status)
        return
    # a sweep: one refused job must not drop the jobs after it (each job is checked on its own)
    captured = io.StringIO()
    with contextlib.redirect_stderr(Tee(sys.stderr, captured)):
        status = run_reporting(cfg, run_dir)
    if status:
        lines = [line for line in captured.getvalue().splitlines() if line.startswith("deltacl: error:")]
        try:
            (run_dir / "error.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
        except OSError:
            pass  # the error line is on stderr already
        FAILED_JOBS.append(f"job {hydra_cfg.job.num} ({run_dir})")


class Tee(io.TextIOBase):
    """A text stream writing to several streams (the error line to stderr and to the job's record)."""

    def __init__(self, *streams) -> None:
        self.streams = streams

    def write(self, text: str) -> int:
        for stream in self.streams:
            stream.write(text)
        return len(text)

    def flush(self) -> None:
        for stream in self.streams:
            stream.flush()


def check_output_dirs(argv: list[str]) -> None:
    """``hydra.run.dir=`` / ``hydra.sweep.dir=`` on the command line must be creatable folders.

    Hydra creates them before deltacl runs, and a file in the way (or a path under a file)
    ends in Hydra's traceback; checked here first, for one line naming the path.
    """
    for arg in argv:
        key, _, value = arg.lstrip("+").partition("=")
        if key not in ("hydra.run.dir", "hydra.sweep.dir") or not value or "${" in value:
            continue
        path = Path(value).expanduser()
        for parent in (path, *path.parents):
            if parent.exists():
                if not parent.is_dir():
                    where = "is a file" if parent == path else f"is under {parent}, a file"
                    raise ConfigError(key, "a folder (or a path where one can be created)", f"{value} ({where})")
                if not os.access(parent, os.W_OK | os.X_OK):
                    raise ConfigError(key, "a writable folder", f"{value} ({parent} is not writable)")
                break


def main() -> None:
    try:
        check_output_dirs(sys.argv[1:])
    except ConfigError as exc:
        print(f"deltacl: error: {exc}", file=sys.stderr)
        sys.exit(2)
    hydra.main(config_path=str(config_dir()), config_name="config", version_base="1.3")(_main)()
    if FAILED_JOBS:  # the sweep ran every job; report the refused ones once more and fail
        print(f"deltacl: error: {len(FAILED_JOBS)} sweep job(s) refused: {', '.join(FAILED_JOBS)} (see error.txt in each)", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
