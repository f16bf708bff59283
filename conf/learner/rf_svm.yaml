# One-vs-rest squared-hinge linear SVM (LinearSVC's objective) on M random Fourier features;
# update warm-starts on the day's windows, regularized toward the previous weights (not exact).
_target_: deltacl.baselines.rf_svm.RFSVM
C: 10.0                   # grid: 50 log values in [1e-3, 1e4]
gamma: 0.5                # grid: 50 log values in [5e-4, 50]
n_features: 500           # M
seed: ${seed}
intercept_scaling: 1.0
max_iter: 200             # Newton iterations of fit
tol: 1.0e-10              # relative gradient norm
update_max_iter: null     # null = max_iter (the update converges)
anchor: previous          # previous: the update is regularized toward the old weights (keeps memory) | zero: plain warm start (forgets)
