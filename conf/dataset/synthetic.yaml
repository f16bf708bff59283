# Embedded default: synthetic DELTA-layout HD-sEMG, generated once into a cache folder
# ($DELTACL_CACHE or ~/.cache/deltacl) and read back through the DELTA loader.
_target_: deltacl.data.synthetic.SyntheticDelta
cache_dir: null
subjects: null        # null = all generated subjects
n_subjects: 1
n_days: 6
n_repetitions: 10
repetition_s: 2.0
fs: 2000.0
powerline: 50.0
shift: 1.0            # scale of the day-to-day shift (0 = none)
seed: ${seed}
