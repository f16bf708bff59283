# k-nearest neighbours (Euclidean, uniform votes; ties go to the tied class with the nearest
# neighbour). update appends the day's windows to the reference set. k* is mostly 1-2 on DELTA.
_target_: deltacl.baselines.knn.KNN
k: 1
