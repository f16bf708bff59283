"""Learners behind one interface (:class:`~deltacl.learners.base.Learner`).

``REGISTRY`` maps each ``learner=<name>`` choice to its class; baselines register here too.
"""

from deltacl.learners.base import Learner
from deltacl.learners.rf_rlsc import RFRLSC
from deltacl.learners.rlsc import RLSC

REGISTRY: dict[str, type[Learner]] = {cls.name: cls for cls in (RLSC, RFRLSC)}

__all__ = ["Learner", "RLSC", "RFRLSC", "REGISTRY"]
