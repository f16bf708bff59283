# TensorBoard events under <run folder>/tensorboard: `tensorboard --logdir outputs`
enabled: true
