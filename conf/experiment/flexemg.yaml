# @package _global_
# The flexemg study of the README (real data, one subject, three days): every learner can be
# swept over it; all 3! = 6 day orders, batch / incremental / joint, hyperparameters on each
# order's first day with selection=fast (5 folds, 8-point axes):
#   python -m deltacl -m +experiment=flexemg hydra/launcher=local \
#       learner=rlsc,rf_rlsc,lda,knn,mlp,random_forest,rf_svm hydra.sweep.dir=runs/flexemg
#   python -m deltacl -m +experiment=flexemg selection=paper hydra/launcher=local learner=rlsc,rf_rlsc hydra.sweep.dir=runs/flexemg_paper
defaults:
  - /scenario: days
  - override /dataset: flexemg
  - override /selection: fast

scenario:
  orders: all
