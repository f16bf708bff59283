# Quick model selection for smoke runs and development: 5 folds and small grids (8 values
# per axis, 8 x 8 for the 2-D grids) spanning the same ranges as selection=paper, so the
# chosen values are coarse versions of the paper's. Same fold rule, scoring and tie-break.
_target_: deltacl.selection.ModelSelection
_convert_: all
name: fast
description: 5 folds, 8-point axes over the SPEC §5 ranges (8 x 8 for 2-D grids)
folds: segments     # segments: whole class x repetition segments out | blocks: blocks inside each segment (0.1)
n_folds: 5          # lowered (and recorded) when the calibration split has fewer segments / windows
gap: 3              # blocks only: window / hop - 1
tie_break: margin    # margin | squared_error | simplicity | least_regularized: chosen by python -m bench selection_study (README)
penalty: 2.0
std_ddof: 0
tie_tol: 1.0e-12
fast_path: true
threads: null       # torch threads while searching; null = the run's threads.selection (conf/config.yaml), a number overrides it
grids:
  knn:
    k: [1, 2, 3, 5, 9, 15, 25, 49]
  mlp:
    hidden_layers: [1, 2]
    units: [25, 100]
  random_forest:
    n_trees: {intspace: [1, 120, 8]}
  rlsc:
    lam: {logspace: [-4, 3, 8]}
  rf_rlsc:
    n_features: [500]
    lam: {logspace: [-4, 3, 8]}
    gamma: {geomspace: [5.0e-4, 50.0, 8]}
  rf_svm:
    n_features: [500]
    C: {logspace: [-3, 4, 8]}
    gamma: {geomspace: [5.0e-4, 50.0, 8]}
  lda: {}
m_study:
  n_features: [10, 50, 200, 500]
