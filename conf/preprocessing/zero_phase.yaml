# The paper's offline chain: notch + Butterworth band-pass, forward-backward, per run.
chain:
  _target_: deltacl.signal.chain.SignalChain
  mode: zero_phase
  notch_quality: 30.0      # notch at the dataset's powerline frequency; null disables it
  band_low: 20.0
  band_high: 500.0         # must stay below fs/2 (use 450 at fs = 1000 Hz)
  band_order: 4
  window_ms: 200.0
  hop_ms: 50.0
# where min-max statistics come from: calibration (the day's calibration split, what a
# device can do) | day (whole day, the paper) | frozen (first training day, reused)
normalization: calibration
