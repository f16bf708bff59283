"""The per-day table printed at the end of a run (batch vs incremental).

Example:
    >>> summary = {"learner": "rlsc", "norm_source": "calibration", "settings": {
    ...     "batch": {"per_day": [0.9, 0.6], "average_accuracy": 0.75, "backward_transfer": 0.0, "forward_transfer": 0.3, "streams": 1},
    ...     "incremental": {"per_day": [0.9, 0.8], "average_accuracy": 0.85, "backward_transfer": -0.01, "forward_transfer": 0.3, "streams": 1}}}
    >>> print(per_day_table(summary))  # doctest: +NORMALIZE_WHITESPACE
    Balanced accuracy per day (mean over test repetitions and streams) - learner rlsc, normalization: calibration
    day    batch  incremental  incr-batch
    1      0.900        0.900      +0.000
    2      0.600        0.800      +0.200
    ACC    0.750        0.850      +0.100
    BWT   +0.000       -0.010      -0.010
    FWT   +0.300       +0.300      +0.000
"""

from __future__ import annotations


def per_day_table(summary: dict) -> str:
    settings = summary["settings"]
    names = [s for s in ("batch", "incremental", "joint", "prequential") if s in settings]
    lines = [
        f"Balanced accuracy per day (mean over test repetitions and streams) - learner {summary['learner']}, "
        f"normalization: {summary['norm_source']}"
    ]
    both = "batch" in names and "incremental" in names
    header = "day  " + "".join(f"{n:>{max(9, len(n) + 2)}}" for n in names) + ("  incr-batch" if both else "")
    lines.append(header)
    widths = [max(9, len(n) + 2) for n in names]
    n_days = len(settings[names[0]]["per_day"])
    for d in range(n_days):
        values = [settings[n]["per_day"][d] for n in names]
        row = f"{d + 1:<5}" + "".join(f"{v:>{w}.3f}" for v, w in zip(values, widths))
        if both:
            row += f"{settings['incremental']['per_day'][d] - settings['batch']['per_day'][d]:>+12.3f}"
        lines.append(row)
    for label, key, sign in (("ACC", "average_accuracy", ""), ("BWT", "backward_transfer", "+"), ("FWT", "forward_transfer", "+")):
        values = [settings[n][key] for n in names]
        row = f"{label:<5}" + "".join(f"{v:>{sign}{w}.3f}" for v, w in zip(values, widths))
        if both:
            row += f"{settings['incremental'][key] - settings['batch'][key]:>+12.3f}"
        lines.append(row)
    return "\n".join(lines)
