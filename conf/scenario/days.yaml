# Domain-incremental: each recording day is one experience (SPEC §6).
_target_: deltacl.scenarios.days.DaysScenario
calibration_repetitions: 2        # per class: the first k repetitions train (day 1) / update (later days); or a budget axis {first: k, later: [j, ...]}: 'scenario.calibration_repetitions={first:2,later:[0,1,2]}' (deltacl/scenarios/budget.py; later 0 = no recording)
settings: [batch, incremental, joint]  # side by side on identical test repetitions (joint = retrain on all seen: upper bound); also renormalize, self_training (label-free), prequential (within-day)
orders: chronological             # chronological | reverse | all | [[0,1,2,...], ...]
evaluate: matrix                  # matrix: every day after every experience | summary: only what per-day, ACC, BWT, FWT need
memory_days: null                 # null: keep every day (the paper) | N >= 1: the model keeps only the last N days (incremental: update, then an exact downdate of day t-N; joint: refit on the kept days)
self_training:                    # the self_training setting (label-free: the day's calibration windows labelled by the model)
  threshold: 0.1                  # margin (best minus second-best confidence, 1.0 = one class apart) a window needs; >= 0
  class_cap: 1.0                  # each class keeps at most ceil(class_cap * n / c) of a day's n windows (1.0 = a balanced share)

# settings: [..., prequential] streams each day's test windows test-then-train after the calibration update:
prequential:
  delay: 0                        # windows between a prediction and its label (window i learned after window i+delay is predicted)
  fraction: 1.0                   # share of test windows labelled (seeded Bernoulli draw per window); 0 = test-only = incremental
  smoothing: 50                   # the report's moving-mean window (windows) of the prequential curves
