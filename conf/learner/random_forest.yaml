# Random forest (scikit-learn's RandomForestClassifier, predicted by a tensor traversal);
# update re-trains on everything seen (cumulative_retrain).
_target_: deltacl.baselines.random_forest.RandomForest
n_trees: 100              # T; grid: 50 integers in 1..120
max_depth: null           # null = grow until the leaves are pure
min_samples_leaf: 1
max_features: sqrt
bootstrap: true
criterion: gini
seed: ${seed}
