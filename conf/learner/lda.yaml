# Linear discriminant analysis (scikit-learn's lsqr solver, empirical priors), exact updates
# of its sufficient statistics. No hyperparameters to select.
_target_: deltacl.baselines.lda.LDA
shrinkage: 0.0      # in [0, 1]; 0 = none, else (1 - s) S + s tr(S)/d I (scikit-learn's convention)
