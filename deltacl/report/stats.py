"""Paired tests over day orders: Wilcoxon signed-rank with a matched-pairs effect size.

The unit is one (subject, order) stream, summarized by its mean per-day accuracy over the
days after the first (where updating can matter). Effect size: the matched-pairs
rank-biserial correlation ``r = (W+ - W-) / (W+ + W-)`` over the non-zero differences
(+1: the first method is better on every pair).

Example:
    >>> r = wilcoxon_paired([0.9, 0.8, 0.95, 0.85, 0.9, 0.92], [0.8, 0.7, 0.9, 0.8, 0.85, 0.9])
    >>> r["n"], r["effect_size"], r["median_difference"] > 0
    (6, 1.0, True)
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
from scipy import stats

from deltacl.learners import RFRLSC, RLSC


def wilcoxon_paired(a: list[float], b: list[float]) -> dict[str, float | int | str]:
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    nonzero = d[d != 0]
    out: dict[str, float | int | str] = {"n": int(d.size), "median_difference": float(np.median(d)) if d.size else float("nan")}
    if nonzero.size == 0:
        out.update(statistic=float("nan"), p_value=1.0 if d.size else float("nan"), effect_size=0.0, note="all differences are zero")
        return out
    ranks = stats.rankdata(np.abs(nonzero))
    plus, minus = ranks[nonzero > 0].sum(), ranks[nonzero < 0].sum()
    test = stats.wilcoxon(d, zero_method="wilcox")
    out.update(statistic=float(test.statistic), p_value=float(test.pvalue), effect_size=float((plus - minus) / (plus + minus)))
    if d.size < 6:
        out["note"] = f"only {d.size} paired streams: the p-value cannot be small (run scenario.orders=all or more subjects)"
    return out


def stream_means(rows: list[dict]) -> dict[tuple[str, str, str, str], float]:
    """(subject, order, setting, learner) -> mean per-day accuracy over day positions >= 1."""
    acc: dict[tuple, list[float]] = defaultdict(list)
    for r in rows:
        if r["step"] == r["day_position"] and r["day_position"] >= 1:
            acc[(r["subject"], r["order"], r["setting"], r["learner"])].append(r["accuracy"])
    return {k: float(np.mean(v)) for k, v in acc.items()}


def comparisons(rows: list[dict]) -> list[dict]:
    """Incremental RF-RLSC vs RLSC, and incremental vs batch for every learner."""
    means = stream_means(rows)
    streams = sorted({(s, o) for s, o, _, _ in means})
    learners = sorted({l for _, _, _, l in means})
    plan = []
    if {RFRLSC.name, RLSC.name} <= set(learners):
        plan.append((f"incremental {RFRLSC.name} vs incremental {RLSC.name}", ("incremental", RFRLSC.name), ("incremental", RLSC.name)))
    for learner in learners:
        plan.append((f"{learner}: incremental vs batch", ("incremental", learner), ("batch", learner)))
    out = []
    for name, first, second in plan:
        pairs = [(means[(s, o, *first)], means[(s, o, *second)]) for s, o in streams if (s, o, *first) in means and (s, o, *second) in means]
        if pairs:
            out.append({"comparison": name, **wilcoxon_paired([p[0] for p in pairs], [p[1] for p in pairs])})
    return out
