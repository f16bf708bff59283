# Hyperparameters come from the learner config as written (no model selection).
name: none
