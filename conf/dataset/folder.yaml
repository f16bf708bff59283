# A lab's own recordings: <root>/<subject>/<day>.h5 | .hdf5 | .npz, one file per day
# (format: the docstring of deltacl/data/folder.py, and the README).
#   python -m deltacl +scenario=days dataset=folder dataset.root=/path/to/study
# fs and powerline are read from the files; the band-pass upper edge follows fs (band_high: auto)
# and the RMS window/hop are rounded to whole samples (recorded in every result row).
_target_: deltacl.data.folder.FolderDataset
root: ???             # required: dataset.root=/path/to/study (relative = from the working directory)
subjects: null        # e.g. [S01, S02]; null = every subject folder
fs: null              # Hz; null = read from the files. Set it to check the filters before loading
powerline: null       # Hz; null = read from the files (every file must agree when set)
