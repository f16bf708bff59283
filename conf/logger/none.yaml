# No logging (results.csv and summary.json are written all the same).
_target_: deltacl.loggers.base.NullLogger
_partial_: true   # the study adds run_dir=<run folder>
