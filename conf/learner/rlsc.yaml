# Linear RLSC with exact Cholesky updates (the paper's Algorithm 1).
_target_: deltacl.learners.RLSC
lam: 1.0
forgetting: 1.0
fit_intercept: true   # a per-class bias (the paper has none; README "Intercept")
