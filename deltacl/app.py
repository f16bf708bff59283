"""``python -m deltacl +scenario=days``: the Hydra application.

Config groups (``conf/``): ``dataset``, ``preprocessing``, ``learner``, ``selection``,
``logger``, and ``scenario`` (not in the defaults: add it with ``+scenario=days``), and the
named studies of ``experiment`` (``+experiment=paper``). Everything is built and checked before
any data is read (:func:`deltacl.scenarios.study.build_study`), so a bad setting fails in a
second with the key at fault; then the run folder itself (free of another process, writable,
and holding no results of other settings: see :mod:`deltacl.scenarios.run_folder`). This module
is the command line around it: Hydra, one error line per refusal, sweeps.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from deltacl.errors import ConfigError, DeltaclError

# registers hydra/sweeper=deltacl (conf/config.yaml's sweeper) in Hydra's ConfigStore; see
# register_sweeper for the class
import hydra_plugins.deltacl_sweeper  # noqa: F401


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
    """Build and check the study (:func:`~deltacl.scenarios.study.build_study`), then run it in
    ``run_dir`` (the folder is taken first: lock, fingerprints, config record); returns the summary."""
    from deltacl.scenarios.study import build_study

    return build_study(cfg).run(run_dir, on_accepted=lambda folder: write_hydra_record(folder, cfg))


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


def register_sweeper() -> None:
    """Make deltacl's sweeper (:mod:`hydra_plugins.deltacl_sweeper`) known to Hydra's plugin registry.

    Hydra finds plugins by listing the ``hydra_plugins`` namespace's folders; an editable install
    (``pip install -e .``) maps that package through an import hook, which the listing does not
    see, so from any folder but the repository's Hydra would not know the sweeper that
    ``conf/config.yaml`` selects. Registering it by hand (Hydra's ``Plugins.register``) works for
    every kind of install.
    """
    from hydra.core.plugins import Plugins

    Plugins.instance().register(hydra_plugins.deltacl_sweeper.DeltaclSweeper)


def main() -> None:
    register_sweeper()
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
