# Domain-incremental: each recording day is one experience (SPEC §6).
_target_: deltacl.scenarios.days.DaysScenario
calibration_repetitions: 2        # per class: the first k repetitions train (day 1) / update (later days)
settings: [batch, incremental, joint]  # side by side on identical test repetitions (joint = retrain on all seen: upper bound; also: prequential)
orders: chronological             # chronological | reverse | all | [[0,1,2,...], ...]
evaluate: matrix                  # matrix: every day after every experience | summary: only what per-day, ACC, BWT, FWT need

# settings: [..., prequential] streams each day's test windows test-then-train after the calibration update:
prequential:
  delay: 0                        # windows between a prediction and its label (window i learned after window i+delay is predicted)
  fraction: 1.0                   # share of test windows labelled (seeded Bernoulli draw per window); 0 = test-only = incremental
  smoothing: 50                   # the report's moving-mean window (windows) of the prequential curves
