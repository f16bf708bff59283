# Multi-layer perceptron (ReLU, Adam, early stopping); update fine-tunes on the day's windows.
_target_: deltacl.baselines.mlp.MLP
hidden_layers: 1          # grid {1, 2, 3}
units: 100                # grid {25, 50, 100}
lr: 0.001                 # Adam learning rate
weight_decay: 0.0001      # Adam L2 weight decay
batch_size: 64
max_epochs: 200
validation_fraction: 0.1  # seeded, per-class held-out share for early stopping
patience: 10              # epochs without a validation-loss gain of min_delta
min_delta: 0.0001
update_epochs: 20         # fine-tuning epochs per update (no early stopping)
seed: ${seed}
