"""Recordings: the DELTA (HDF5), flexemg (.mat), own-recordings (folder) and synthetic data sets.

Each data set implements :class:`~deltacl.data.dataset.Dataset` and returns
:class:`~deltacl.data.recording.Recording` days; :mod:`deltacl.data.matv5` checks MAT files
before scipy reads them. Adding a data set: one module with a class implementing the protocol
and one YAML in ``conf/dataset/`` whose ``_target_`` names it.
"""

from deltacl.data.dataset import APP_ATTRIBUTES, Dataset
from deltacl.data.delta import DeltaDataset
from deltacl.data.flexemg import FlexEMGDataset
from deltacl.data.folder import FolderDataset
from deltacl.data.recording import Recording
from deltacl.data.synthetic import SyntheticDelta

__all__ = ["APP_ATTRIBUTES", "Dataset", "DeltaDataset", "FlexEMGDataset", "FolderDataset", "Recording", "SyntheticDelta"]
