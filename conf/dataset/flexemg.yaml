# @package _global_
# flexemg (Moin et al., ISCAS 2018): real 64-channel HD-sEMG, one subject, 3 sessions (days),
# 1 kHz, 60 Hz mains; rest + fist/raise/lower/open. See shared/data/flexemg/ORIGIN.md.
#   python -m deltacl +scenario=days dataset=flexemg
# Global package: this file also sets the band-pass upper edge, since Nyquist is 500 Hz at
# 1 kHz (config.yaml lists preprocessing before dataset, so this value wins over the
# preprocessing file; the command line still overrides both).
preprocessing:
  chain:
    band_high: 450.0
dataset:
  _target_: deltacl.data.flexemg.FlexEMGDataset
  root: ../shared/data/flexemg   # relative paths resolve against the working directory (run from the project root)
  subjects: null                 # null = every subject found (001)
  sessions: null                 # e.g. [1, 3]; null = all (days are numbered 0.. in session order)
  trim: 0.2                      # fraction of each 5 s period (holds and first rest) unlabeled at both ends
  fs: 1000.0                     # checked: flexemg is 1 kHz (read by the app to check the filters)
  powerline: 60.0                # checked: 60 Hz mains (USA)
  timerest: 5000                 # expected p.timerest (samples)
  timegest: 5000                 # expected p.timegest (samples)
  n_samples: 28000               # expected rows of raw; null = any length >= timerest + 4 * timegest
  extra_columns: warn            # non-zero values in raw columns 64..95: warn | error | ignore
