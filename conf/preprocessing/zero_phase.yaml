# The paper's offline chain: notch + Butterworth band-pass, forward-backward, per run.
chain:
  _target_: deltacl.signal.chain.SignalChain
  mode: zero_phase
  notch_quality: 30.0      # notch at the dataset's powerline frequency; null disables it (no mains frequency needed)
  band_low: 20.0
  band_high: auto          # auto = min(500, 0.45 fs) per recording; a number below fs/2; null = high-pass only
  band_order: 4
  window_ms: 200.0
  hop_ms: 50.0
  round_to_samples: true   # window/hop rounded to whole samples (e.g. at 512 Hz); the values used are in every row
# where min-max statistics come from: calibration (the day's calibration split, what a
# device can do) | day (whole day, the paper) | frozen (first training day, reused)
normalization: calibration
