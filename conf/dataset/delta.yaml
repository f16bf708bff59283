# The DELTA dataset (Zenodo 10.5281/zenodo.10801000) in its published layout:
#   <root>/P01/0/P01_00.h5 ... <root>/P07/5/P07_05.h5
_target_: deltacl.data.delta.DeltaDataset
root: ???             # required: dataset.root=/path/to/DELTA
n_channels: 64
n_repetitions: 10
fs: 2000.0
powerline: 50.0
subjects: null        # e.g. [P01, P07]; null = all
days: null            # e.g. [0, 1, 2]; null = all
class_names: [rest, hand_closing, hand_opening, wrist_pronation, wrist_supination, wrist_flexion, wrist_extension]   # label values 0..6
