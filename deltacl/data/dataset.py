"""What a data set provides: the :class:`Dataset` protocol the runner and the app read.

A data set is one class, named by the ``_target_`` of its YAML in ``conf/dataset/`` (its other
keys are the constructor's arguments). It provides:

* ``subjects() -> list[str]``: the subject names, in study order;
* ``load_subject(subject) -> list[Recording]``: that subject's days, day 0 first, each a
  :class:`~deltacl.data.recording.Recording` (EMG ``(n, channels)``, labels and repetitions
  ``(n,)``, fs, mains, class names) that passes ``Recording.validate()``;

and, where they exist, the attributes the application reads (:data:`APP_ATTRIBUTES`):

* ``fs`` (Hz) and ``powerline`` (Hz, or ``None`` where the recordings store no mains): read
  before any filtering when the config does not set ``dataset.fs`` / ``dataset.powerline``, to
  check the signal chain against the data;
* ``class_names``: the names of the labels ``0..c-1``; the export checks its safe gesture
  against them;
* ``root``: the folder the recordings are read from; the run folder keeps a digest of every file
  under it, so that resuming a run on other recordings is refused.

Bad recordings raise :class:`~deltacl.errors.DataFormatError` (file, field, expected, got) and
bad settings :class:`~deltacl.errors.ConfigError` (``dataset.<key>``), before any result is
written. Every shipped data set satisfies the protocol (``tests/data/test_dataset.py``).

Example:
    >>> class NoRecordings:
    ...     root, fs, powerline, class_names = None, 1000.0, 50.0, ("rest", "fist")
    ...     def subjects(self):
    ...         return ["S1"]
    ...     def load_subject(self, subject):
    ...         return []
    >>> isinstance(NoRecordings(), Dataset), isinstance(object(), Dataset)
    (True, False)
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from deltacl.data.recording import Recording

#: attributes the application reads from a data set where it has them (see the module docstring)
APP_ATTRIBUTES = ("root", "fs", "powerline", "class_names")


@runtime_checkable
class Dataset(Protocol):
    """Subjects and their days of recordings (``isinstance`` checks the two methods only: the
    attributes of :data:`APP_ATTRIBUTES` may be properties that read files)."""

    def subjects(self) -> list[str]: ...

    def load_subject(self, subject: str) -> list[Recording]: ...
