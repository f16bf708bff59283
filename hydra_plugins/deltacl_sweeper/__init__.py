"""deltacl's Hydra sweeper: Hydra's basic sweeper, composing each job's config once, not twice.

Hydra's basic sweeper composes every job of a batch to check it (``validate_batch_is_legal``:
a bad override fails the sweep before any job runs), and then its launcher composes each job
again to run it. A compose of deltacl's config takes ~0.11 s here, so this sweeper keeps the
configs the check made and hands each to the launcher once: the same checks, the same order,
the same configs (a copy made at the check), one compose per job. Select it with
``hydra/sweeper: deltacl`` (``conf/config.yaml`` does); ``hydra/sweeper=basic`` restores Hydra's.

With Hydra's in-process launcher each job runs its config as it was when its batch was checked
(Hydra's own sweeper composes each job as it starts, so a config file edited mid-sweep changes
the jobs after the edit). A launcher that runs jobs in other processes (``hydra/launcher=local``,
``slurm``) composes there from the plain loader (:meth:`ComposedOnce.__reduce__`), as before,
and this sweeper then keeps no copies.

Composing ``conf/config.yaml`` needs this module imported (its ConfigStore entry):
``deltacl.app`` and ``deltacl.conf`` import it, and :func:`deltacl.app.register_sweeper` makes
the class known to Hydra's plugin registry.

Example::

    python -m deltacl -m +scenario=days learner=rlsc,rf_rlsc   # 4 composes (2 at Hydra's start, 1 a job), not 6
"""

# no `from __future__ import annotations`: Hydra's plugin scan runs this module outside
# sys.modules, where dataclasses cannot resolve string annotations
import contextlib
import copy
from dataclasses import dataclass
from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple

from hydra._internal.core_plugins.basic_sweeper import BasicSweeperConf
from hydra.core.config_loader import ConfigLoader
from hydra.core.config_store import ConfigStore
from hydra.core.object_type import ObjectType
from hydra.plugins.sweeper import Sweeper
from hydra.types import HydraContext, RunMode, TaskFunction
from omegaconf import DictConfig, OmegaConf


@dataclass
class DeltaclSweeperConf(BasicSweeperConf):
    """The basic sweeper's settings (``max_batch_size``, ``params``), for this class."""

    _target_: str = "hydra_plugins.deltacl_sweeper.DeltaclSweeper"


ConfigStore.instance().store(group="hydra/sweeper", name="deltacl", node=DeltaclSweeperConf, provider="deltacl")


class ComposedOnce(ConfigLoader):
    """A config loader whose :meth:`load_sweep_config` hands a job's config, composed once, to
    two calls: the batch's check (inside :meth:`checking`) and then the launcher's.

    Inside :meth:`checking` each compose keeps a copy (the check's caller may change its own);
    a later call with the same master config and overrides takes that copy, once. Any other
    call composes and keeps nothing. Each check starts with nothing kept, so copies a launcher
    did not take never pile up across batches. At most ``capacity`` copies (~130 KB each) are
    kept: in a larger batch the jobs after the first ``capacity`` are composed twice, as Hydra
    does. Every other method is the wrapped loader's.

    >>> class Loader:  # stands in for Hydra's; see tests/test_sweeper.py for the real one
    ...     def load_sweep_config(self, master_config, sweep_overrides):
    ...         return OmegaConf.create({"job": list(sweep_overrides)})
    >>> once, master = ComposedOnce(Loader()), OmegaConf.create({})
    >>> with once.checking():
    ...     checked = once.load_sweep_config(master, ["seed=1"])
    >>> launched = once.load_sweep_config(master, ["seed=1"])  # the kept copy
    >>> launched == checked and launched is not checked, len(once._kept)
    (True, 0)
    """

    def __init__(self, loader: ConfigLoader, capacity: int = 256) -> None:
        self.loader = loader
        self.capacity = capacity
        self._keeping = False
        self._kept: Dict[Tuple[str, ...], Tuple[DictConfig, DictConfig]] = {}

    @contextlib.contextmanager
    def checking(self) -> Iterator[None]:
        """Keep a copy of each config composed in this block (a batch's check), dropping those
        of earlier batches."""
        self._kept.clear()
        self._keeping = True
        try:
            yield
        finally:
            self._keeping = False

    def load_sweep_config(self, master_config: DictConfig, sweep_overrides: List[str]) -> DictConfig:
        key = tuple(sweep_overrides)
        kept = self._kept.pop(key, None)
        if kept is not None and kept[0] is master_config:
            return kept[1]
        config = self.loader.load_sweep_config(master_config, sweep_overrides)
        if self._keeping and len(self._kept) < self.capacity:  # full: keep what is kept (dropping
            # the oldest instead would miss every job of a batch larger than the capacity)
            self._kept[key] = (master_config, copy.deepcopy(config))
        return config

    def __reduce__(self) -> tuple:
        # another process (joblib, submitit) composes for itself: it gets the plain loader,
        # not this process's kept configs
        return (_plain, (self.loader,))

    def load_configuration(self, config_name: Optional[str], overrides: List[str], run_mode: RunMode, from_shell: bool = True, validate_sweep_overrides: bool = True) -> DictConfig:
        return self.loader.load_configuration(config_name, overrides, run_mode, from_shell, validate_sweep_overrides)

    def get_search_path(self) -> Any:
        return self.loader.get_search_path()

    def get_sources(self) -> Any:
        return self.loader.get_sources()

    def list_groups(self, parent_name: str) -> List[str]:
        return self.loader.list_groups(parent_name)

    def get_group_options(self, group_name: str, results_filter: Optional[ObjectType] = ObjectType.CONFIG, config_name: Optional[str] = None, overrides: Optional[List[str]] = None) -> List[str]:
        return self.loader.get_group_options(group_name, results_filter, config_name, overrides)

    def compute_defaults_list(self, config_name: Optional[str], overrides: List[str], run_mode: RunMode) -> Any:
        return self.loader.compute_defaults_list(config_name, overrides, run_mode)


def _plain(loader: ConfigLoader) -> ConfigLoader:
    return loader


class DeltaclSweeper(Sweeper):
    """Hydra's basic sweeper (``BasicSweeper``) over a :class:`ComposedOnce` config loader.

    It holds a ``BasicSweeper`` rather than subclassing it: Hydra's plugin scan runs the
    modules of its own plugins again, so the class a subclass was made from would no longer be
    the one its methods name; the one looked up at :meth:`setup` always is.
    """

    def __init__(self, max_batch_size: Optional[int] = None, params: Optional[Dict[str, str]] = None) -> None:
        super().__init__()
        self.max_batch_size, self.params = max_batch_size, params
        self.basic: Optional[Sweeper] = None

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        from hydra._internal.core_plugins.basic_launcher import BasicLauncher
        from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

        loader = ComposedOnce(hydra_context.config_loader)
        hydra_context = HydraContext(config_loader=loader, callbacks=hydra_context.callbacks)
        basic = BasicSweeper(max_batch_size=self.max_batch_size, params=self.params)
        basic.setup(hydra_context=hydra_context, task_function=task_function, config=config)
        #: whether the launcher composes here, with this loader: Hydra's in-process launcher
        #: does; joblib's and submitit's compose in their own processes (from a pickled, plain
        #: loader), so keeping copies for them would only cost time and memory
        self.keeps_configs = isinstance(basic.launcher, BasicLauncher)
        if self.keeps_configs:
            check = basic.validate_batch_is_legal

            def check_keeping(batch: Sequence[Sequence[str]]) -> None:
                with loader.checking():
                    check(batch)

            basic.validate_batch_is_legal = check_keeping  # type: ignore[method-assign]
        self.basic = basic
        self.hydra_context, self.config, self.launcher = hydra_context, config, basic.launcher

    def sweep(self, arguments: List[str]) -> Any:
        assert self.basic is not None, "DeltaclSweeper.sweep before setup"
        return self.basic.sweep(arguments)


__all__: Sequence[str] = ("ComposedOnce", "DeltaclSweeper", "DeltaclSweeperConf")
