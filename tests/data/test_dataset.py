"""Every shipped data set satisfies :class:`deltacl.data.Dataset` and has the attributes the app reads.

Each is built on tiny files (:mod:`deltacl.testing.fixtures`) and checked against what it
returns: ``fs``, ``powerline`` and ``class_names`` are those of its recordings, ``root`` the
folder they came from. A YAML in ``conf/dataset/`` naming a class not covered here fails
:func:`test_every_dataset_config_is_covered`.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra.utils import get_class
from omegaconf import OmegaConf

import deltacl.data
from deltacl.data import APP_ATTRIBUTES, Dataset, DeltaDataset, FlexEMGDataset, FolderDataset, Recording, SyntheticDelta
from deltacl.testing.fixtures import delta_dataset, flex_dataset, folder_dataset, write_delta_study, write_flex_study, write_folder_study

CONF = Path(__file__).resolve().parents[2] / "conf" / "dataset"


def build_delta(tmp_path: Path) -> DeltaDataset:
    write_delta_study(tmp_path, n_subjects=1)
    return delta_dataset(tmp_path)


def build_flexemg(tmp_path: Path) -> FlexEMGDataset:
    write_flex_study(tmp_path, subjects=("001",))
    return flex_dataset(tmp_path)


def build_folder(tmp_path: Path) -> FolderDataset:
    write_folder_study(tmp_path, "h5", n_subjects=1)
    return folder_dataset(tmp_path)


def build_synthetic(tmp_path: Path) -> SyntheticDelta:
    return SyntheticDelta(tmp_path, n_days=1, fs=1000.0, repetition_s=0.25, n_repetitions=2)


BUILDERS = {DeltaDataset: build_delta, FlexEMGDataset: build_flexemg, FolderDataset: build_folder, SyntheticDelta: build_synthetic}


@pytest.mark.parametrize("cls", BUILDERS, ids=lambda c: c.__name__)
def test_shipped_dataset_satisfies_the_protocol(cls, tmp_path):
    dataset = BUILDERS[cls](tmp_path)
    assert isinstance(dataset, Dataset)
    subjects = dataset.subjects()
    assert subjects and all(isinstance(s, str) for s in subjects)
    days = dataset.load_subject(subjects[0])
    assert days and all(isinstance(r, Recording) for r in days)
    for rec in days:
        rec.validate()
    assert all(hasattr(dataset, name) for name in APP_ATTRIBUTES)
    assert dataset.fs == days[0].fs and dataset.powerline == days[0].powerline
    assert tuple(dataset.class_names) == tuple(days[0].class_names)
    root = Path(dataset.root).resolve()
    assert root.is_dir() and tmp_path.resolve() in {root, *root.parents}  # the files written above


def test_what_is_not_a_dataset_is_refused_by_isinstance():
    class SubjectsOnly:
        def subjects(self) -> list[str]:
            return ["S1"]

    assert not isinstance(SubjectsOnly(), Dataset)


def test_every_dataset_config_is_covered():
    configs = [OmegaConf.load(path) for path in sorted(CONF.glob("*.yaml"))]
    targets = {cfg.get("_target_") or cfg.dataset._target_ for cfg in configs}  # flexemg.yaml is a global package
    assert {get_class(target) for target in targets} == set(BUILDERS)
    assert all(getattr(deltacl.data, cls.__name__) is cls for cls in BUILDERS)
