# Domain-incremental: each recording day is one experience (SPEC §6).
_target_: deltacl.scenarios.days.DaysScenario
calibration_repetitions: 2        # per class: the first k repetitions train (day 1) / update (later days); or a budget axis {first: k, later: [j, ...]}: 'scenario.calibration_repetitions={first:2,later:[0,1,2]}' (deltacl/scenarios/budget.py; later 0 = no recording)
settings: [batch, incremental, joint]  # side by side on identical test repetitions (joint = retrain on all seen: upper bound)
orders: chronological             # chronological | reverse | all | [[0,1,2,...], ...]
evaluate: matrix                  # matrix: every day after every experience | summary: only what per-day, ACC, BWT, FWT need
