# @package hydra.launcher
# Local parallel workers (hydra-joblib-launcher): python -m deltacl -m hydra/launcher=local ...
defaults:
  - joblib
n_jobs: 2          # one worker per core on a 2-core machine
backend: loky
prefer: processes
