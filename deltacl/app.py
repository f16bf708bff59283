"""``python -m deltacl +scenario=days``: the Hydra application.

Config groups (``conf/``): ``dataset``, ``preprocessing``, ``learner``, ``selection``,
``logger``, and ``scenario`` (not in the defaults: add it with ``+scenario=days``).
Everything is instantiated and checked before any data is read, so a bad setting fails in
a second with the key at fault.
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from hydra.utils import instantiate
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
    from deltacl.loggers.tensorboard import TensorBoardLogger
    from deltacl.report.table import per_day_table
    from deltacl.scenarios.runner import StudyConfig, run_study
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
    chain = build("preprocessing.chain", cfg.preprocessing.chain)
    make_learner = lambda **params: instantiate(cfg.learner, **params)  # noqa: E731 - a fresh learner per stream
    selection = None if cfg.selection.name == "none" else build("selection", cfg.selection)
    learner_name = build("learner", cfg.learner).name  # constructing one validates its hyperparameters
    fs, powerline = cfg.dataset.get("fs"), cfg.dataset.get("powerline")
    if fs is not None and powerline is not None:  # datasets whose rate is configured up front
        chain.check(float(fs), float(powerline))  # raises on impossible band edges or windows
    dataset = build("dataset", cfg.dataset)
    if fs is None or powerline is None:  # read from the data (the folder format): check before any filtering
        chain.check(float(dataset.fs), dataset.powerline)
    OmegaConf.save(cfg, run_dir / "config.yaml", resolve=True)
    logger = TensorBoardLogger(run_dir, enabled=bool(cfg.logger.enabled))
    try:
        summary = run_study(
            dataset,
            chain,
            make_learner,
            scenario,
            run_dir,
            StudyConfig(
                learner_name=learner_name,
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


def export_controllers(run_dir: Path, export_cfg: DictConfig) -> list[Path]:
    """Write a TorchScript controller for every checkpoint of the configured setting."""
    import warnings

    import torch

    from deltacl.export.build import controller_from_checkpoint, save_controller

    written = []
    for ckpt in sorted((run_dir / "checkpoints").glob(f"*__{export_cfg.setting}.pt")):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r".*torch\.jit.*deprecated")
            controller = controller_from_checkpoint(ckpt, n_vote=int(export_cfg.n_vote), dtype=getattr(torch, export_cfg.dtype))
            written.append(save_controller(controller, run_dir / "controllers" / ckpt.name, ckpt))
    print(f"exported {len(written)} controller(s) to {run_dir / 'controllers'}")
    return written


def base_params(learner_cfg: DictConfig) -> dict:
    """The learner config as constructor arguments (Hydra's ``_target_`` & co. dropped)."""
    params = OmegaConf.to_container(learner_cfg, resolve=True)
    return {k: v for k, v in params.items() if not (k.startswith("_") and k.endswith("_"))}


def _main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        run(cfg, run_dir)
    except DeltaclError as exc:
        print(f"deltacl: error: {exc}", file=sys.stderr)
        sys.exit(2)
    except InstantiationException as exc:  # a component refused its config values
        cause = exc.__cause__ or exc
        if isinstance(cause, DeltaclError | ValueError | TypeError):
            print(f"deltacl: error: {cause}", file=sys.stderr)
            sys.exit(2)
        raise
    except OmegaConfBaseException as exc:  # e.g. a bad interpolation: a config error, not a crash
        print(f"deltacl: error: {exc}", file=sys.stderr)
        sys.exit(2)


def main() -> None:
    hydra.main(config_path=str(config_dir()), config_name="config", version_base="1.3")(_main)()


if __name__ == "__main__":
    main()
