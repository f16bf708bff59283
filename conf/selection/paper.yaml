# Model selection exactly as the paper (SPEC §5): 10-fold CV on day 1's calibration split,
# score = mean - 2 std of the fold balanced accuracies, ties by the validation margin, then
# the simplest model (each learner class's simplicity()). Grids use the generators of
# deltacl.selection.grids: range [start, stop) | linspace/intspace [lo, hi, n] |
# logspace [exp_lo, exp_hi, n] | geomspace [lo, hi, n].
_target_: deltacl.selection.ModelSelection
_convert_: all
name: paper
description: SPEC §5 grids, 10 folds (whole class x repetition segments out, ties by the validation margin)
folds: segments     # segments: whole class x repetition segments out | blocks: blocks inside each segment (0.1)
n_folds: 10         # lowered (and recorded) when the calibration split has fewer segments / windows
gap: 3              # blocks only: window / hop - 1 = 200 ms / 50 ms - 1: no training window overlaps a validation window
tie_break: margin    # margin | squared_error | simplicity | least_regularized: chosen by python -m bench selection_study (README)
penalty: 2.0        # score = mean - 2 std over the folds
std_ddof: 0
tie_tol: 1.0e-12
fast_path: true     # RLSC / RF-RLSC: all lambdas of a fold from one eigendecomposition
threads: null       # torch threads while searching; null = the run's threads.selection (conf/config.yaml), a number overrides it
# The grids are the learner classes' own (each class's hyperparameter_grid(), SPEC §5):
# kNN k 1..49, MLP {1, 2, 3} layers x {25, 50, 100} units, random forest 50 tree counts in
# 1..120, RLSC 50 lambdas in [1e-4, 1e3], RF-RLSC 50 x 50 lambdas x gammas in [5e-4, 50],
# RF-SVM 50 x 50 C in [1e-3, 1e4] x gammas, LDA none. A key here overrides (or adds to) a
# class's grid, e.g. +selection.grids.knn.k=[1,2,3].
grids:
  rf_rlsc:
    n_features: [500]      # M fixed after the accuracy-vs-M study (m_study): 2500 points
  rf_svm:
    n_features: [500]
m_study:                                       # RF-RLSC CV score vs M; exact Gaussian kernel as upper bound
  n_features: [10, 20, 50, 100, 200, 500, 1000]
