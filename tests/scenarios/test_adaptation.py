"""Label-free daily adaptation: the ``renormalize`` and ``self_training`` settings (deltacl.scenarios.adaptation)."""

from __future__ import annotations

import csv
import math

import pytest
import torch

from conftest import make_recording
from deltacl.errors import ConfigError, DataFormatError
from deltacl.learners import RLSC
from deltacl.scenarios.adaptation import SelfTraining, confidence_scores, norm_source_for, self_train_day, self_training_step
from deltacl.scenarios.days import DaysScenario
from deltacl.scenarios.experiences import DaySplits, NormSource, Split, experiences_for_order
from deltacl.scenarios.runner import StudyConfig, run_study
from deltacl.scenarios.store import StreamFacts, check_rows
from deltacl.signal.chain import SignalChain

N_DAYS, N_CLASSES = 3, 3
CHAIN = SignalChain(band_high=450.0)
ORDER = (0, 1, 2)


class MemoryDataset:
    """Days of one subject, each with another channel gain (a shift the frozen statistics miss)."""

    def __init__(self) -> None:
        self.days = [make_recording(n_classes=N_CLASSES, n_repetitions=4, rep_samples=600, day=d, seed=d, gain=1.0 + 0.5 * d) for d in range(N_DAYS)]

    def subjects(self):
        return ["S1"]

    def load_subject(self, subject):
        return list(self.days)


@pytest.fixture(scope="module")
def days():
    return [DaySplits.from_windows(CHAIN.features(r), 2, N_CLASSES) for r in MemoryDataset().days]


def label_free(days, order=ORDER):
    """The experiences of a label-free setting (each day's own calibration statistics)."""
    return experiences_for_order(days, order, norm_source_for("self_training", "frozen"))


FACTS = StreamFacts("S1", "rlsc", N_CLASSES, "calibration", "zero_phase", 200.0, 50.0, 0)


def run(exps, setting, learner=lambda: RLSC(lam=0.1), **scenario):
    return DaysScenario(settings=[setting], **scenario).run_stream(exps, setting, learner, FACTS)


def study(tmp_path, settings, norm_source="calibration", **scenario):
    config = StudyConfig(learner_cls=RLSC, norm_source=norm_source, progress=False)
    run_study(MemoryDataset(), CHAIN, lambda: RLSC(lam=0.1), DaysScenario(settings=settings, **scenario), tmp_path, config)
    with open(tmp_path / "results.csv") as f:
        return list(csv.DictReader(f))


def by_key(rows, setting):
    return {(r["order"], r["step"], r["day"], r["test_repetition"]): r["accuracy"] for r in rows if r["setting"] == setting}


def test_renormalize_changes_no_weights(days):
    exps = label_free(days)
    first = RLSC(lam=0.1).fit(exps[0].calibration.x, exps[0].calibration.y).state_dict()
    for n in range(1, N_DAYS + 1):  # the model after every day
        state = run(exps[:n], "renormalize").learner.state_dict()
        assert state.keys() == first.keys() and all(torch.equal(state[k], first[k]) for k in first)


def test_with_the_calibration_source_renormalize_is_batch(tmp_path):
    rows = study(tmp_path, ["batch", "renormalize"], orders="all")
    batch, renormalize = by_key(rows, "batch"), by_key(rows, "renormalize")
    assert batch and batch == renormalize
    assert {r["norm_source"] for r in rows} == {"calibration"}


def test_with_the_frozen_source_the_label_free_rows_record_and_use_the_day_statistics(tmp_path, days):
    rows = study(tmp_path, ["batch", "renormalize", "self_training"], norm_source="frozen", self_training={"threshold": 0.1})
    assert {(r["setting"], r["norm_source"]) for r in rows} == {("batch", "frozen"), ("renormalize", "calibration"), ("self_training", "calibration")}
    own, frozen = label_free(days)[1], experiences_for_order(days, ORDER, "frozen")[1]
    assert torch.equal(own.stats.minimum, days[1].stats("calibration").minimum) and not torch.equal(own.test.x, frozen.test.x)
    assert {(r["pseudo_labelled"], r["pseudo_label_accuracy"]) for r in rows if r["setting"] != "self_training"} == {("0", "nan")}
    steps = {(int(r["step"]), int(r["pseudo_labelled"]), r["pseudo_label_accuracy"]) for r in rows if r["setting"] == "self_training"}
    assert {(s, n, a) for s, n, a in steps if s == 0} == {(0, 0, "nan")}
    assert all(n > 0 and 0.0 <= float(a) <= 1.0 for s, n, a in steps if s > 0)


def reference_self_training(exps, threshold):
    """Independent: batch re-fits on day-1 calibration + every window whose RLSC margin (top-2 of
    ``x W``) is above ``threshold``, labelled by the model of the day before (no class cap)."""
    x, y = exps[0].calibration.x, exps[0].calibration.y
    model, counts = RLSC(lam=0.1).fit(x, y), []
    for exp in exps[1:]:
        top = torch.topk(model.scores(exp.calibration.x), 2, dim=1)
        keep = (top.values[:, 0] - top.values[:, 1]) > threshold
        counts.append(int(keep.sum()))
        x, y = torch.cat([x, exp.calibration.x[keep]]), torch.cat([y, model.classes[top.indices[keep, 0]]])
        model = RLSC(lam=0.1).fit(x, y)
    return model, counts


@pytest.mark.parametrize("threshold", [0.0, 0.3])
def test_self_trained_rlsc_equals_a_batch_fit_on_exactly_the_pseudo_labelled_windows(days, threshold):
    exps = label_free(days)
    result = run(exps, "self_training", self_training={"threshold": threshold, "class_cap": 100.0})
    reference, counts = reference_self_training(exps, threshold)
    assert counts[0] > 0
    assert torch.allclose(result.learner.weights, reference.weights, atol=1e-8, rtol=0)
    added = {r.step: r.pseudo_labelled for r in result.rows}
    assert [added[s] for s in range(1, N_DAYS)] == counts and added[0] == 0


def test_the_labelled_data_is_untouched(days):
    exps = label_free(days)
    before = [[t.clone() for s in (e.calibration, e.test) for t in (s.x, s.y, s.repetitions)] for e in exps]
    run(exps, "self_training", self_training={"threshold": 0.0})
    after = [[t for s in (e.calibration, e.test) for t in (s.x, s.y, s.repetitions)] for e in exps]
    assert all(torch.equal(a, b) for ea, eb in zip(after, before) for a, b in zip(ea, eb))


def test_a_threshold_nothing_passes_is_renormalize(days):
    exps = label_free(days)
    high = run(exps, "self_training", self_training={"threshold": 1e6})
    renormalize = run(exps, "renormalize")
    assert [r.accuracy for r in high.rows] == [r.accuracy for r in renormalize.rows]
    assert all(r.pseudo_labelled == 0 and math.isnan(r.pseudo_label_accuracy) for r in high.rows)
    assert torch.equal(high.learner.weights, renormalize.learner.weights)


@pytest.mark.parametrize("cap", [0.1, 0.5])
def test_the_class_cap_is_respected(days, cap):
    exps = label_free(days)
    model = RLSC(lam=0.1).fit(exps[0].calibration.x, exps[0].calibration.y)
    x = exps[1].calibration.x
    index, labels = self_training_step(model, x, 0.0, cap)
    per_class = torch.bincount(labels, minlength=N_CLASSES)
    assert 0 < int(per_class.max()) <= math.ceil(cap * x.shape[0] / N_CLASSES)
    assert bool((index[1:] > index[:-1]).all())  # time order, each window once


def test_an_empty_calibration_split_is_a_no_op_day(days):
    exps = label_free(days)
    model = RLSC(lam=0.1).fit(exps[0].calibration.x, exps[0].calibration.y)
    weights = model.weights.clone()
    d = exps[0].calibration.x.shape[1]
    empty = Split(torch.zeros(0, d, dtype=torch.float64), torch.zeros(0, dtype=torch.int64), torch.zeros(0, dtype=torch.int64))
    added = self_train_day(model, empty, SelfTraining(0.0, 1.0))
    assert added.count == 0 and math.isnan(added.accuracy) and torch.equal(model.weights, weights)


def test_the_confidence_scale_of_log_odds_learners_is_a_posterior(days):
    from baselines.lda import LDA

    exps = label_free(days)
    lda = LDA().fit(exps[0].calibration.x, exps[0].calibration.y)
    p = confidence_scores(lda, exps[1].calibration.x)
    assert torch.allclose(p.sum(dim=1), torch.ones(p.shape[0], dtype=p.dtype)) and bool((p >= 0).all())
    assert torch.equal(p.argmax(dim=1), lda.scores(exps[1].calibration.x).argmax(dim=1))


@pytest.mark.parametrize("value, key", [({"threshold": -0.5}, "threshold"), ({"class_cap": 0}, "class_cap"), ({"threshold": True}, "threshold"), ({"margin": 1}, "self_training")])
def test_bad_self_training_config(value, key):
    with pytest.raises(ConfigError, match=f"scenario.self_training(.{key})?:"):
        DaysScenario(self_training=value)


def test_the_config_holds_the_self_training_defaults(compose):
    cfg = compose(["+scenario=days"])
    rule = DaysScenario(**{k: v for k, v in cfg.scenario.items() if k != "_target_"}).self_training
    assert rule == SelfTraining(float(cfg.scenario.self_training.threshold), float(cfg.scenario.self_training.class_cap))
    assert str(norm_source_for("batch", NormSource.FROZEN)) == "frozen"
    assert rule == SelfTraining()  # the defaults: the code's, the config's and an old run folder's (ADDED_KEYS) agree
    from deltacl.scenarios.run_folder import ADDED_KEYS

    assert {k: v for k, v in ADDED_KEYS.items() if k.startswith("scenario.self_training.")} == {f"scenario.self_training.{k}": v for k, v in vars(rule).items()}


def test_the_row_checks_accept_nan_and_refuse_bad_pseudo_label_columns(tmp_path, days):
    result = run(label_free(days), "self_training", self_training={"threshold": 0.0})
    from deltacl.scenarios.store import rows_to_csv

    path = tmp_path / "results.csv"
    path.write_text(rows_to_csv(result.rows))
    assert len(check_rows(path)) == len(result.rows)
    text = path.read_text().splitlines()
    bad = text[-1].rsplit(",", 1)[0] + ",1.5"
    path.write_text("\n".join([*text[:-1], bad]) + "\n")
    with pytest.raises(DataFormatError, match="pseudo_label_accuracy"):
        check_rows(path)


def test_the_report_writes_the_study_tables_and_figure(tmp_path):
    from deltacl.report.adaptation import write_adaptation_report
    from deltacl.report.results import load_results

    study(tmp_path, ["batch", "renormalize", "self_training", "incremental"], norm_source="frozen", self_training={"threshold": 0.1})
    results = load_results([tmp_path])
    written = write_adaptation_report(results.per_day_rows(), tmp_path / "report", "test")
    assert sorted(p.name for p in written) == ["adaptation.csv", "adaptation.md", "adaptation.png", "adaptation_pseudo_labels.csv", "adaptation_pseudo_labels.md"]
    with open(tmp_path / "report" / "adaptation.csv") as f:
        table = list(csv.DictReader(f))
    assert [r["setting"] for r in table] == ["batch", "renormalize", "self_training", "incremental"]
    assert results.settings() == ["batch", "renormalize", "self_training", "incremental"]
