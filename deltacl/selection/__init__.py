"""Model selection on day 1's calibration split (SPEC §5), frozen afterwards.

* :mod:`~deltacl.selection.folds` — the fold rules: ``segments`` (whole class x repetition
  segments held out, class-major; the default) and ``blocks`` (contiguous blocks inside each
  segment with a gap of ``window / hop - 1`` windows); :func:`make_folds` adapts them to short
  data and says what it used.
* :mod:`~deltacl.selection.search` — generic grid search, ``mean - 2 std`` scoring, and the
  tie rules (``margin`` by default; ``squared_error``, ``simplicity`` — the learner class's
  own order, strongest regularization / smallest model first, :func:`simplicity_key` — and
  ``least_regularized``).
* :mod:`~deltacl.selection.rlsc_fast` — ridge learner classes with ``fast_cv_keys`` (RLSC,
  RF-RLSC): all lambdas of a fold from one eigendecomposition; the accuracy-vs-M study
  (classes with ``supports_m_study``) with the exact Gaussian kernel as bound.
* :mod:`~deltacl.selection.grids` — the YAML grid generators (``logspace``, ``range``, ...).
* :class:`ModelSelection` — the ``selection=`` config group (``paper``, ``fast``).
"""

from deltacl.selection.folds import FOLD_RULES, make_folds, overlap_gap, segment_block_folds, segment_out_folds
from deltacl.selection.grids import expand_grid, grid_points, grid_size
from deltacl.selection.model_selection import ModelSelection, base_params_from_config
from deltacl.selection.rlsc_fast import FeatureCountStudy, feature_count_study, kernel_rlsc_cv, rlsc_grid_search
from deltacl.selection.search import Row, SearchResult, choose, grid_search, simplicity_key

__all__ = [
    "FOLD_RULES", "make_folds", "segment_out_folds",
    "FeatureCountStudy", "ModelSelection", "Row", "SearchResult", "base_params_from_config", "choose", "expand_grid",
    "feature_count_study", "grid_points", "grid_search", "grid_size", "kernel_rlsc_cv", "overlap_gap", "rlsc_grid_search",
    "segment_block_folds", "simplicity_key",
]
