# deltacl defaults. The scenario is deliberately NOT in the defaults list: choose it with
#   python -m deltacl +scenario=days
# preprocessing comes before dataset so that a dataset file (e.g. flexemg, 1 kHz) can set
# the preprocessing values its sampling rate needs; the command line still overrides both.
defaults:
  - preprocessing: zero_phase
  - dataset: synthetic
  - learner: rf_rlsc
  - selection: none
  - logger: tensorboard
  - _self_

seed: 0            # recorded in every result row; seeds the random features and the data
progress: true     # progress bar while running
checkpoints: true  # final model of every stream under <run folder>/checkpoints
export:            # TorchScript controller(s) at the end of the run (needs checkpoints)
  enabled: false   # true: <run folder>/controllers/<checkpoint name>.pt for each stream of `setting`
  setting: incremental
  n_vote: 5
  dtype: float32

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
