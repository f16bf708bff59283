"""deltacl's Hydra sweeper: Hydra's basic sweeper, composing each job's config once, not twice.

Hydra's basic sweeper composes every job of a batch to check it (``validate_batch_is_legal``:
a bad override fails the sweep before any job runs), and then its launcher composes each job
again to run it. A compose of deltacl's config takes ~0.11 s (a quarter of the whole work of a
warm 2-job study), so this sweeper keeps the configs the check made and hands each to the
launcher once: the same checks, the same order, the same configs (a copy made at the check),
one compose per job. Select it with ``hydra/sweeper: deltacl`` (``conf/config.yaml`` does);
``hydra/sweeper=basic`` restores Hydra's own.

A launcher that runs jobs in other processes (``hydra/launcher=local``, ``slurm``) receives
the plain config loader (:meth:`ComposedOnce.__reduce__`) and composes there, as before.
Each job then runs the config as it was when its batch was checked, also with the basic
launcher (Hydra's composes each job when it starts, so a config file edited mid-sweep would
change the jobs after the edit).

Example (the sweeper is Hydra's, with the loader wrapped)::

    python -m deltacl -m +scenario=days learner=rlsc,rf_rlsc   # 2 composes + the first, not 4 + 1
"""

# no `from __future__ import annotations`: Hydra's plugin scan runs this module outside
# sys.modules, where dataclasses cannot resolve string annotations
import copy
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

from hydra.core.config_loader import ConfigLoader
from hydra.core.config_store import ConfigStore
from hydra.core.object_type import ObjectType
from hydra.plugins.sweeper import Sweeper
from hydra.types import HydraContext, RunMode, TaskFunction
from omegaconf import DictConfig


@dataclass
class DeltaclSweeperConf:
    _target_: str = "hydra_plugins.deltacl_sweeper.DeltaclSweeper"
    max_batch_size: Optional[int] = None
    params: Optional[Dict[str, str]] = None


ConfigStore.instance().store(group="hydra/sweeper", name="deltacl", node=DeltaclSweeperConf, provider="deltacl")


class ComposedOnce(ConfigLoader):
    """A config loader whose :meth:`load_sweep_config` keeps a copy of what it composed and
    gives that copy, once, to the next call with the same master config and overrides.

    The sweeper's check composes a job; the launcher's call for the same job then takes the
    kept copy instead of composing again. Any other call composes (and keeps a copy for its
    repeat). At most ``capacity`` copies are kept (~130 KB each): in a batch larger than
    that, the jobs after the first ``capacity`` are composed twice, as Hydra does. Every other method
    is the wrapped loader's.
    """

    def __init__(self, loader: ConfigLoader, capacity: int = 256) -> None:
        self.loader = loader
        self.capacity = capacity
        self._kept: Dict[Tuple[str, ...], Tuple[DictConfig, DictConfig]] = {}

    def load_sweep_config(self, master_config: DictConfig, sweep_overrides: List[str]) -> DictConfig:
        key = tuple(sweep_overrides)
        kept = self._kept.pop(key, None)
        if kept is not None and kept[0] is master_config:
            return kept[1]
        config = self.loader.load_sweep_config(master_config, sweep_overrides)
        if len(self._kept) < self.capacity:  # full: keep what is kept (dropping the oldest
            # instead would miss every job of a batch larger than the capacity)
            self._kept[key] = (master_config, copy.deepcopy(config))  # the caller may change its own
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
        from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

        loader = hydra_context.config_loader
        if not isinstance(loader, ComposedOnce):
            hydra_context = HydraContext(config_loader=ComposedOnce(loader), callbacks=hydra_context.callbacks)
        self.basic = BasicSweeper(max_batch_size=self.max_batch_size, params=self.params)
        self.basic.setup(hydra_context=hydra_context, task_function=task_function, config=config)

    def sweep(self, arguments: List[str]) -> Any:
        assert self.basic is not None, "DeltaclSweeper.sweep before setup"
        return self.basic.sweep(arguments)


__all__: Sequence[str] = ("ComposedOnce", "DeltaclSweeper", "DeltaclSweeperConf")
