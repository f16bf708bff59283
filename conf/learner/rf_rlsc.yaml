# RF-RLSC: RLSC on M random Fourier features of a Gaussian kernel (the paper's classifier).
_target_: deltacl.learners.RFRLSC
lam: 0.01
gamma: 0.5
n_features: 500
seed: ${seed}
forgetting: 1.0     # 1.0 = the paper (no forgetting)
fit_intercept: false   # the random features need no bias (README "Intercept")
