# TensorBoard events under <run folder>/tensorboard: `tensorboard --logdir outputs`
_target_: deltacl.loggers.tensorboard.TensorBoardLogger
_partial_: true   # the study adds run_dir=<run folder>
enabled: true
