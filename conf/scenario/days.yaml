# Domain-incremental: each recording day is one experience (SPEC §6).
_target_: deltacl.scenarios.days.DaysScenario
calibration_repetitions: 2        # per class: the first k repetitions train (day 1) / update (later days)
settings: [batch, incremental, joint]  # side by side on identical test repetitions (joint = retrain on all seen: upper bound)
orders: chronological             # chronological | reverse | all | [[0,1,2,...], ...]
evaluate: matrix                  # matrix: every day after every experience | summary: only what per-day, ACC, BWT, FWT need
memory_days: null                 # null: keep every day (the paper) | N >= 1: the model keeps only the last N days (incremental: update, then an exact downdate of day t-N; joint: refit on the kept days)
