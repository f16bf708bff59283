"""The valid export settings, shared by ``python -m deltacl.export`` and ``export.*`` of a run.

A run checks them before any work (:func:`check_export_settings`), so a bad choice never
costs a whole study; the export CLI offers the same choices to argparse.

Example:
    >>> check_export_settings("incremental", 5, "float32", ("batch", "incremental", "joint"))
    >>> check_export_settings("incremental", 5, "float16", ("batch", "incremental"))
    Traceback (most recent call last):
    ...
    deltacl.errors.ConfigError: export.dtype: expected one of ['float32', 'float64'] (float16 gave NaN scores on 59 of 100 clean ticks), got 'float16'
"""

from __future__ import annotations

import math
from typing import Any, Sequence

from deltacl.errors import ConfigError

#: streams whose final model can be exported (``joint`` re-fits from scratch: no device update rule)
EXPORT_SETTINGS = ("incremental", "batch")
#: dtypes of the per-tick computation: float32 for the device, float64 for parity checks.
#: float16 is not offered: the squared filter output of real EMG overflows it (NaN scores).
EXPORT_DTYPES = ("float32", "float64")
#: majority-vote length bounds: 1 = no smoothing; 1000 decisions = 50 s at a 50 ms hop
N_VOTE_RANGE = (1, 1000)


def check_n_vote(n_vote: object, key: str = "export.n_vote") -> int:
    low, high = N_VOTE_RANGE
    if isinstance(n_vote, bool) or not isinstance(n_vote, int) or not low <= n_vote <= high:
        raise ConfigError(key, f"an integer in [{low}, {high}] (decisions in the majority vote)", n_vote)
    return n_vote


def check_controller_settings(n_vote: Any, dtype: Any, fault_limit: Any = None, safe_gesture: Any = None, prefix: str = "export") -> None:
    """The controller's own settings: vote length, tick dtype, fault limit, safe gesture
    (``None``: not given, the controller's default); a :class:`ConfigError` naming the key."""
    check_n_vote(n_vote, f"{prefix}.n_vote")
    if dtype not in EXPORT_DTYPES:
        hint = " (float16 gave NaN scores on 59 of 100 clean ticks)" if dtype == "float16" else ""
        raise ConfigError(f"{prefix}.dtype", f"one of {list(EXPORT_DTYPES)}{hint}", dtype)
    if fault_limit is not None and (isinstance(fault_limit, bool) or not isinstance(fault_limit, (int, float)) or not math.isfinite(fault_limit) or fault_limit <= 0):
        raise ConfigError(f"{prefix}.fault_limit", "a finite positive amplitude in the recording's unit (e.g. the ADC full scale)", fault_limit)
    if safe_gesture is not None and (isinstance(safe_gesture, bool) or not isinstance(safe_gesture, (int, str)) or (isinstance(safe_gesture, int) and safe_gesture < 0)):
        raise ConfigError(f"{prefix}.safe_gesture", "a label index >= 0 or a class name", safe_gesture)


def check_export_settings(setting: object, n_vote: object, dtype: object, scenario_settings: Sequence[str], fault_limit: Any = None, safe_gesture: Any = None) -> None:
    """Raise :class:`ConfigError` naming the first ``export.*`` key a run could not export with."""
    if setting not in EXPORT_SETTINGS:
        raise ConfigError("export.setting", f"one of {list(EXPORT_SETTINGS)}", setting)
    if setting not in scenario_settings:
        raise ConfigError("export.setting", f"a setting the scenario runs (scenario.settings = {list(scenario_settings)})", setting)
    check_controller_settings(n_vote, dtype, fault_limit, safe_gesture)


def check_export_against_data(window: int, hop: int, safe_gesture: Any, class_names: Sequence[str] | None) -> None:
    """What an export needs of the recordings, checked once their rate and classes are known
    (before the study): the RMS window a whole number of hops (the controller streams RMS by
    hop-long blocks) and a safe gesture among the classes."""
    if window % hop != 0:
        raise ConfigError(
            "preprocessing.chain.window_ms",
            f"a window that is a whole number of hops for the exported controller (here {window} and {hop} samples)",
            window,
        )
    if class_names is None or safe_gesture is None:
        return
    names = list(class_names)
    if isinstance(safe_gesture, str) and safe_gesture not in names and not safe_gesture.isdigit():
        raise ConfigError("export.safe_gesture", f"a label index or one of the class names {names}", safe_gesture)
    index = int(safe_gesture) if not isinstance(safe_gesture, str) or safe_gesture.isdigit() else names.index(safe_gesture)
    if not 0 <= index < len(names):
        raise ConfigError("export.safe_gesture", f"a label in [0, {len(names) - 1}] ({names})", safe_gesture)
