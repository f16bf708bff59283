# @package _global_
# The paper's protocol on DELTA (SPEC §2-§6): zero-phase filters, min-max statistics of the
# whole day, every one of the 6! = 720 day orders, batch and incremental side by side on the
# same 8 test repetitions, hyperparameters by 10-fold CV on each order's first day (SPEC §5 grids):
#   python -m deltacl +experiment=paper dataset.root=/data/DELTA
#   python -m deltacl -m +experiment=paper dataset.root=/data/DELTA learner=rlsc,rf_rlsc,lda,knn,mlp,random_forest,rf_svm
defaults:
  - /scenario: days
  - override /dataset: delta
  - override /preprocessing: zero_phase
  - override /selection: paper

preprocessing:
  normalization: day        # the paper's offline choice (SPEC §3.4)
scenario:
  calibration_repetitions: 2
  settings: [batch, incremental]
  orders: all
  evaluate: summary         # only the cells per-day accuracy, ACC, BWT and FWT need (720 orders)
