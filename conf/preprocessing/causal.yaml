# What the prosthesis can run: the same filters, causal (state carried sample by sample).
defaults:
  - zero_phase
  - _self_
chain:
  mode: causal
