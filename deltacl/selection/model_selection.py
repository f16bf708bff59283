"""The ``selection=`` config group: one object that knows the folds, the scoring and the grids.

``conf/selection/paper.yaml`` (SPEC §5 exactly) and ``conf/selection/fast.yaml`` (small grids
for quick runs) instantiate :class:`ModelSelection`; ``conf/selection/none.yaml`` has no
target (``name: none``: the learner config's values are used as written).

Every entry point takes the learner *class*: its grid is the class's
``hyperparameter_grid()`` unless the config's ``grids.<learner_cls.name>`` replaces it, its
tie-break order is the class's ``simplicity``, and its fast path (if any) the class's
``fast_cv_keys`` / ``fast_cv_features``.

Example:
    >>> from deltacl.learners import RLSC
    >>> sel = ModelSelection(name="demo", n_folds=4, grids={"rlsc": {"lam": {"logspace": [-2, 1, 4]}}})
    >>> y = torch.arange(3).repeat_interleave(16); reps = torch.arange(2).repeat_interleave(8).repeat(3)
    >>> x = torch.rand(48, 4, generator=torch.Generator().manual_seed(0), dtype=torch.float64) + y[:, None]
    >>> res = sel.select(RLSC, {"lam": 1.0, "forgetting": 1.0}, x, y, reps)
    >>> res.method, len(res.rows), sorted(res.params)
    ('fast', 4, ['forgetting', 'lam'])
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from typing import Any

import torch

from deltacl.errors import ConfigError
from deltacl.learners.base import Learner
from deltacl.selection.folds import FOLD_RULES, Fold, FoldPlan, make_folds
from deltacl.selection.grids import expand_grid, grid_size
from deltacl.selection.rlsc_fast import FeatureCountStudy, feature_count_study, rlsc_grid_search, supports_fast_path
from deltacl.selection.search import PENALTY, TIE_BREAKS, TIE_TOL, SearchResult, grid_search, no_search
from deltacl.threads import check_count, torch_threads


def _plain(value: Any) -> Any:
    """OmegaConf containers as plain dicts and lists (Hydra passes them unless ``_convert_: all``)."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf

        if isinstance(value, (DictConfig, ListConfig)):
            return OmegaConf.to_container(value, resolve=True)
    except ImportError:  # pragma: no cover - omegaconf is a dependency
        pass
    return value


def base_params_from_config(learner_cfg: Mapping[str, Any]) -> dict[str, Any]:
    """A learner config (e.g. ``cfg.learner``) as constructor arguments: Hydra's ``_..._`` keys dropped."""
    params = _plain(learner_cfg)
    return {k: v for k, v in dict(params).items() if not (k.startswith("_") and k.endswith("_"))}


class ModelSelection:
    """Folds, scoring and per-learner grids (SPEC §5).

    Args:
        name: the config's name (recorded with every result).
        folds: the fold rule, ``"segments"`` (whole class x repetition segments out, the
            default) or ``"blocks"`` (blocks inside each segment, deltacl 0.1); see
            :mod:`~deltacl.selection.folds`.
        n_folds: ``K`` of K-fold CV on day 1's calibration split (10 in the paper); lowered,
            with a note in the selection record, when the data are too short.
        gap: ``blocks`` only: windows left out on each side of a validation block
            (``window / hop - 1``).
        tie_break: how grid points tied on the score are ordered, one of
            :data:`~deltacl.selection.search.TIE_BREAKS` (default ``margin``, chosen by
            ``python -m bench selection_study``; README "Model selection that generalizes").
        penalty: score = mean - ``penalty`` * std over the folds (2 in the paper).
        std_ddof: delta degrees of freedom of that std (0: population std).
        tie_tol: scores within this of the best are tied (then the simplest wins, see
            :func:`~deltacl.selection.search.simplicity_key`).
        fast_path: use :mod:`~deltacl.selection.rlsc_fast` for a class with ``fast_cv_keys``
            (RLSC, RF-RLSC) when they cover the grid.
        grids: ``{learner_cls.name: {parameter: values or generator}}`` (see
            :mod:`~deltacl.selection.grids`): values that override (or add to) keys of that
            class's own ``hyperparameter_grid()``, the single source of the grids (see
            :meth:`grid_for`); a one-value list pins a key. A learner missing here is searched
            over its class's grid; a class with an empty grid is not searched.
        m_study: ``{"n_features": [...]}`` of the accuracy-vs-M study (learner classes with
            ``supports_m_study``, i.e. RF-RLSC), optionally with
            fixed ``lam`` / ``gamma`` (default: the values passed to :meth:`m_study`).
        threads: torch threads while searching (restored after; ``None``: unchanged). An
            override: the shipped configs leave it ``null`` and :func:`~deltacl.scenarios.study.build_study`
            fills it from the run's ``threads.selection`` (:mod:`deltacl.threads`; 1 by default:
            on a shared 2-core machine the fast path runs ~5x faster single-threaded).
        description: free text.
    """

    def __init__(
        self,
        name: str = "paper",
        folds: str = "segments",
        n_folds: int = 10,
        gap: int = 3,
        penalty: float = PENALTY,
        std_ddof: int = 0,
        tie_tol: float = TIE_TOL,
        tie_break: str = "margin",
        fast_path: bool = True,
        grids: Mapping[str, Mapping[str, Any]] | None = None,
        m_study: Mapping[str, Any] | None = None,
        threads: int | None = None,
        description: str = "",
    ) -> None:
        if folds not in FOLD_RULES:
            hint = " (the fold count is selection.n_folds)" if isinstance(folds, (int, float)) and not isinstance(folds, bool) else ""
            raise ConfigError("selection.folds", f"a fold rule, one of {list(FOLD_RULES)}{hint}", folds)
        if isinstance(n_folds, bool) or not isinstance(n_folds, (int, float)) or int(n_folds) != n_folds or n_folds < 2:
            raise ConfigError("selection.n_folds", "an integer >= 2", n_folds)
        if tie_break not in TIE_BREAKS:
            raise ConfigError("selection.tie_break", f"one of {list(TIE_BREAKS)}", tie_break)
        if int(gap) != gap or gap < 0:
            raise ConfigError("selection.gap", "an integer >= 0", gap)
        if not penalty >= 0:
            raise ConfigError("selection.penalty", "a number >= 0", penalty)
        if int(std_ddof) != std_ddof or std_ddof not in (0, 1):
            raise ConfigError("selection.std_ddof", "0 or 1", std_ddof)
        if not penalty < float("inf"):
            raise ConfigError("selection.penalty", "a finite number >= 0", penalty)
        if not 0 <= tie_tol < float("inf"):
            raise ConfigError("selection.tie_tol", "a number >= 0", tie_tol)
        self.name = str(name)
        self.fold_rule = str(folds)
        self.folds = int(n_folds)
        self.gap = int(gap)
        self.tie_break = str(tie_break)
        self.penalty = float(penalty)
        self.std_ddof = int(std_ddof)
        self.tie_tol = float(tie_tol)
        self.fast_path = bool(fast_path)
        self.threads = check_count("selection.threads", threads)
        self.description = str(description or "")
        grids = _plain(grids) or {}
        if not isinstance(grids, Mapping):
            raise ConfigError("selection.grids", "a mapping {learner: {parameter: values}}", grids)
        self.grids: dict[str, dict[str, list[Any]]] = {str(k): expand_grid(v, f"selection.grids.{k}") for k, v in grids.items()}
        study = dict(_plain(m_study) or {})
        unknown = set(study) - {"n_features", "lam", "gamma"}
        if unknown:
            raise ConfigError("selection.m_study", "keys among n_features, lam, gamma", sorted(unknown))
        self.m_study_config = study
        self.m_study_n_features: list[int] = [int(m) for m in expand_grid({"n_features": study["n_features"]}, "selection.m_study")["n_features"]] if "n_features" in study else []

    def __repr__(self) -> str:
        sizes = {k: grid_size(g) if g else 0 for k, g in self.grids.items()}
        return f"ModelSelection(name={self.name!r}, folds={self.fold_rule!r}, n_folds={self.folds}, gap={self.gap}, tie_break={self.tie_break!r}, penalty={self.penalty}, grid sizes={sizes})"

    def describe(self) -> dict[str, Any]:
        """What a result row should record about the selection."""
        return {
            "selection": self.name, "fold_rule": self.fold_rule, "folds": self.folds, "gap": self.gap, "tie_break": self.tie_break,
            "penalty": self.penalty, "std_ddof": self.std_ddof, "tie_tol": self.tie_tol, "threads": self.threads,
        }

    # -- pieces -----------------------------------------------------------------------
    def grid_for(self, learner_cls: type[Learner]) -> dict[str, list[Any]]:
        """The expanded grid of a learner class: its own ``hyperparameter_grid()`` with the
        config's ``grids[learner_cls.name]`` overriding (or adding) keys; the config's keys
        come first, in their order, then the class's other keys.

        Example:
            >>> from deltacl.learners import RFRLSC
            >>> grid = ModelSelection(grids={"rf_rlsc": {"n_features": [500], "gamma": [0.5]}}).grid_for(RFRLSC)
            >>> {k: len(v) for k, v in grid.items()}
            {'n_features': 1, 'gamma': 1, 'lam': 50}
        """
        cls = _learner_class(learner_cls)
        own = expand_grid(cls.hyperparameter_grid(), f"{cls.__name__}.hyperparameter_grid()")
        override = self.grids.get(cls.name, {})
        return {**override, **{k: v for k, v in own.items() if k not in override}}

    def make_folds(self, y: torch.Tensor, repetitions: torch.Tensor) -> list[Fold]:
        """The configured folds of a calibration split (see :mod:`~deltacl.selection.folds`)."""
        return self.plan_folds(y, repetitions).folds

    def plan_folds(self, y: torch.Tensor, repetitions: torch.Tensor) -> FoldPlan:
        """The folds and what was used to make them (fewer folds / a smaller gap on short data)."""
        return make_folds(self.fold_rule, y, repetitions, self.folds, self.gap)

    # -- the entry points ---------------------------------------------------------------
    def select(self, learner_cls: type[Learner], base_params: Mapping[str, Any], x: torch.Tensor, y: torch.Tensor, repetitions: torch.Tensor) -> SearchResult:
        """Choose the hyperparameters of ``learner_cls`` on one calibration split.

        Args:
            learner_cls: the :class:`~deltacl.learners.base.Learner` class (``RLSC``, ``KNN``, ...).
            base_params: the learner's constructor arguments (grid values override them; a
                Hydra config is accepted, ``_target_`` dropped).
            x: ``(n, d)`` normalized features, y: ``(n,)`` labels, repetitions: ``(n,)``, in
                recording order (each (class, repetition) segment contiguous).

        Returns:
            a :class:`SearchResult`; ``result.params`` builds the chosen learner. A learner
            with an empty grid returns ``base_params`` unsearched (``method == "none"``).
        """
        cls = _learner_class(learner_cls)
        base = base_params_from_config(base_params)
        grid = self.grid_for(cls)
        if not grid:
            return no_search(cls, base)
        self.check(cls, base, n_inputs=int(x.shape[1]) if x.ndim == 2 else None, n_train=int(x.shape[0]))
        x, y, repetitions = _check_data(x, y, repetitions)
        plan = self.plan_folds(y, repetitions)
        options = {"penalty": self.penalty, "ddof": self.std_ddof, "tol": self.tie_tol, "tie_break": self.tie_break}
        with torch_threads(self.threads):
            if self.fast_path and supports_fast_path(cls, grid):
                result = rlsc_grid_search(cls, base, grid, x, y, plan.folds, **options)
            else:
                result = grid_search(cls, base, grid, x, y, plan.folds, **options)
        result.extra.update(self.describe())
        result.extra.update(folds=plan.n_folds, gap=plan.gap, fold_note=plan.note)
        return result

    def m_study(
        self, learner_cls: type[Learner], base_params: Mapping[str, Any], x: torch.Tensor, y: torch.Tensor, repetitions: torch.Tensor, lam: float | None = None, gamma: float | None = None
    ) -> FeatureCountStudy:
        """CV score vs M (``m_study.n_features``) of a class with ``supports_m_study`` (RF-RLSC),
        with the exact-kernel upper bound.

        ``lam`` / ``gamma``: the config's ``m_study`` values, else these arguments, else
        ``base_params``' (e.g. pass the values a first :meth:`select` chose).
        """
        cls = _learner_class(learner_cls)
        if not cls.supports_m_study:
            raise ConfigError("selection.m_study", f"a learner on random Fourier features (supports_m_study), not {cls.__name__}", cls.name)
        if not self.m_study_n_features:
            raise ConfigError("selection.m_study.n_features", "a list of M values for the accuracy-vs-M study")
        base = base_params_from_config(base_params)
        lam = self.m_study_config.get("lam", lam if lam is not None else base.get("lam"))
        gamma = self.m_study_config.get("gamma", gamma if gamma is not None else base.get("gamma"))
        if lam is None or gamma is None:
            raise ConfigError("selection.m_study", "lam and gamma (in the config, the arguments or base_params)", {"lam": lam, "gamma": gamma})
        x, y, repetitions = _check_data(x, y, repetitions)
        with torch_threads(self.threads):
            return feature_count_study(cls, x, y, self.make_folds(y, repetitions), self.m_study_n_features, float(lam), float(gamma), base_params=base, penalty=self.penalty, ddof=self.std_ddof)

    def check(self, learner_cls: type[Learner], base_params: Mapping[str, Any], n_inputs: int | None = None, n_train: int | None = None, calibration_repetitions: int | None = None) -> None:
        """Everything about this selection that the config alone decides, before any data:
        grid keys and values (each value builds the learner; a refusal names
        ``selection.grids.<learner>.<key>``), the fold rule against the calibration
        repetitions, and, given the sizes, the memory of the largest grid point."""
        if self.fold_rule == "segments" and calibration_repetitions is not None and calibration_repetitions < 2:
            raise ConfigError(
                "selection.folds",
                f"'blocks' with scenario.calibration_repetitions = {calibration_repetitions} (segment-out folds hold out whole repetitions: every class needs 2+)",
                self.fold_rule,
            )
        cls = _learner_class(learner_cls)
        grid = self.grid_for(cls)
        if not grid:
            return
        self._check_grid_keys(cls, grid)
        base = base_params_from_config(base_params)
        for key, values in grid.items():
            for value in values:
                try:
                    cls(**{**base, key: value})
                except (ValueError, TypeError) as exc:
                    raise ConfigError(f"selection.grids.{cls.name}.{key}", f"values {cls.__name__} accepts ({exc})", value) from None
        memory_key = cls.memory_key
        if n_inputs is not None and n_train is not None and memory_key in grid:
            from deltacl.learners.memory import check_memory

            largest = cls(**{**base, memory_key: max(grid[memory_key])})
            check_memory(largest, n_inputs, n_train, key=f"selection.grids.{cls.name}.{memory_key}")

    @staticmethod
    def _check_grid_keys(cls: type[Learner], grid: Mapping[str, Any]) -> None:
        signature = inspect.signature(cls.__init__)
        if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in signature.parameters.values()):
            return
        accepted = set(signature.parameters) - {"self"}
        unknown = [k for k in grid if k not in accepted]
        if unknown:
            raise ConfigError(f"selection.grids.{cls.name}.{unknown[0]}", f"a constructor argument of {cls.__name__}: one of {sorted(accepted)}", unknown[0])


def _learner_class(learner_cls: object) -> type[Learner]:
    """``learner_cls`` itself when it is a Learner class; a TypeError for anything else (a
    registry name from the old API included: the selection takes the class)."""
    if not (isinstance(learner_cls, type) and issubclass(learner_cls, Learner)):
        raise TypeError(f"ModelSelection: expected a Learner class (e.g. deltacl.learners.RLSC), got {learner_cls!r}")
    return learner_cls


def _check_data(x: torch.Tensor, y: torch.Tensor, repetitions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    if not isinstance(x, torch.Tensor) or x.ndim != 2 or not torch.is_floating_point(x):
        raise ValueError(f"select: x must be a floating (n, d) tensor, got {getattr(x, 'shape', type(x))}")
    y, repetitions = torch.as_tensor(y), torch.as_tensor(repetitions)
    if y.shape != (x.shape[0],) or repetitions.shape != (x.shape[0],):
        raise ValueError(f"select: x {tuple(x.shape)}, y {tuple(y.shape)} and repetitions {tuple(repetitions.shape)} must share n")
    return x, y.to(torch.int64), repetitions.to(torch.int64)
