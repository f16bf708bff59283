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
  - override hydra/sweeper: deltacl   # Hydra's basic sweeper, one compose per job (hydra_plugins/deltacl_sweeper)
  - _self_

seed: 0            # recorded in every result row; seeds the random features and the data
progress: true     # progress bar while running
threads:           # torch intra-op threads per hot path (deltacl/threads.py; evidence: python -m bench threads)
  default: 1       # the whole run: filtering, fit, update, prediction; null = torch's own setting (OMP_NUM_THREADS)
  selection: null  # each model-selection search; null = as default (a selection config's own `threads` overrides both)
  filtering: 2     # recordings of a subject filtered at a time, each on one torch thread; null = as default
checkpoints: true  # final model of every stream under <run folder>/checkpoints
export:            # TorchScript controller(s) at the end of the run (needs checkpoints)
  enabled: false   # true: <run folder>/controllers/<checkpoint name>.pt for each stream of `setting`
  setting: incremental
  n_vote: 5
  dtype: float32   # float32 (the device) | float64 (parity checks)
  fault_limit: 1.0e+5   # |sample| above this (recording units, e.g. the ADC full scale) is a fault: held, counted, safe gesture
  safe_gesture: 0       # label index or class name the hand falls back to while the window holds a fault
cache:             # the feature cache: each subject's filtered RMS windows, reused by later runs (deltacl/signal/feature_cache.py)
  features: true   # false: filter every recording on every run
  dir: null        # null: <dataset.cache_dir>/features when the dataset sets one, else $DELTACL_CACHE/features or ~/.cache/deltacl/features
  max_gb: 5.0      # the folder is bounded: least recently used entries are removed first

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  output_subdir: null   # deltacl writes .hydra/ itself once the run folder accepted the run (a refused re-run keeps the record)
