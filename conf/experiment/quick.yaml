# @package _global_
# A study in seconds (synthetic data: 3 days of 4 repetitions of 0.5 s at 1 kHz), to try a
# setting or a new component end to end before the real run:
#   python -m deltacl +experiment=quick
#   python -m deltacl +experiment=quick learner=knn preprocessing.normalization=frozen
defaults:
  - /scenario: days
  - override /dataset: synthetic

dataset:
  fs: 1000.0
  repetition_s: 0.5
  n_repetitions: 4
  n_days: 3
preprocessing:
  chain:
    band_high: 450.0
