"""``ResultRow``: results.csv written before the typed row reads back, and writes back byte for byte
(with the columns added since at their defaults)."""

from __future__ import annotations

import math

import pytest

from deltacl.errors import DataFormatError
from deltacl.scenarios.store import COLUMNS, DEFAULTS, ResultRow, ResultStore, StreamFacts, UnitKey, check_rows, order_groups, rows_to_csv, unit_names

#: two rows in the format written before ResultRow existed (main at 642acf8: same header, same value text)
OLD_RESULTS = (
    "subject,order,setting,learner,update_rule,step,trained_day,day,day_position,test_repetition,accuracy,n_windows,"
    "n_classes,norm_source,filter_mode,window_ms,hop_ms,seed,hyperparameters\n"
    'P01,0-1-2,batch,rf_rlsc,none,0,0,0,0,2,0.9166666666666666,27,7,calibration,zero_phase,200.0,50.0,0,"{""fit_intercept"": false, ""forgetting"": 1.0, ""gamma"": 0.5, ""lam"": 0.01, ""n_features"": 64, ""seed"": 0}"\n'
    'P01,0-1-2,incremental,rf_rlsc,exact,2,2,1,1,3,1.0,27,7,calibration,zero_phase,200.0,50.0,0,"{""fit_intercept"": false, ""forgetting"": 1.0, ""gamma"": 0.5, ""lam"": 0.01, ""n_features"": 64, ""seed"": 0}"\n'
)


def test_an_old_results_csv_reads_into_typed_rows_and_writes_back_identically(tmp_path):
    path = tmp_path / "results.csv"
    path.write_text(OLD_RESULTS)
    rows = [ResultRow.from_csv_dict(r) for r in check_rows(path)]
    assert [(r.setting, r.step, r.accuracy, r.window_ms) for r in rows] == [("batch", 0, 0.9166666666666666, 200.0), ("incremental", 2, 1.0, 200.0)]
    assert rows_to_csv(rows) == OLD_RESULTS
    old_header = tuple(OLD_RESULTS.split("\n")[0].split(","))  # COLUMNS less the columns appended since, each with a default
    assert old_header == COLUMNS[: len(old_header)] and all(name in DEFAULTS for name in COLUMNS[len(old_header):])
    assert all(r.pseudo_labelled == 0 and math.isnan(r.pseudo_label_accuracy) for r in rows)  # the neutral values
    assert all(r.memory_days == 0 for r in rows)


def test_rows_are_made_from_the_stream_facts_and_stored_under_their_unit(tmp_path):
    facts = StreamFacts("P 1", "rlsc", 3, "frozen", "causal", 200.0, 50.0, 7)
    row = facts.row(order="1-0", setting="incremental", update_rule="exact", step=1, trained_day=0, day=1, day_position=0,
                    test_repetition=2, accuracy=0.5, n_windows=10, hyperparameters='{"lam": 0.1}')
    assert (row.subject, row.seed, row.norm_source, row.order) == ("P 1", 7, "frozen", "1-0")
    store = ResultStore(tmp_path)
    (group,) = order_groups([(1, 0)])
    store.write(UnitKey("P 1", group.name, "incremental", "rlsc"), [row])
    assert ResultStore(tmp_path).rows() == [row]
    with pytest.raises(TypeError):
        facts.row(order="1-0")  # a row needs every result column


def test_group_names_are_made_and_found_in_one_place():
    groups = order_groups([(2, 0, 1), (2, 1, 0), (0, 1, 2)])
    assert [g.name for g in groups] == ["first2", "0-1-2"]
    assert all(g.name in unit_names("-".join(map(str, order))) for g in groups for order in g.orders)


def test_a_row_in_the_wrong_part_is_refused(tmp_path):
    path = tmp_path / UnitKey("P01", "first1", "batch", "rf_rlsc").filename()
    path.write_text(OLD_RESULTS)
    with pytest.raises(DataFormatError, match="a row of the unit"):
        check_rows(path, path.name)


@pytest.mark.parametrize("column, text", [("window_ms", "abc"), ("hop_ms", "inf"), ("accuracy", "1.5"), ("accuracy", "nan")])
def test_a_bad_number_is_refused_naming_its_column(tmp_path, column, text):
    import csv
    import io

    header, first, _ = OLD_RESULTS.splitlines()
    values = next(csv.reader([first]))
    values[header.split(",").index(column)] = text
    path = tmp_path / "results.csv"
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(values)
    path.write_text(header + "\n" + buf.getvalue())
    with pytest.raises(DataFormatError, match=f"line 2: {column}"):
        check_rows(path)


def test_consolidate_and_rows_reads_the_parts_once_and_equals_both_calls(tmp_path, monkeypatch):
    import deltacl.scenarios.store as store_module

    facts = StreamFacts("P 1", "rlsc", 3, "frozen", "causal", 200.0, 50.0, 7)
    store = ResultStore(tmp_path)
    for order, (group,) in (("1-0", order_groups([(1, 0)])), ("0-1", order_groups([(0, 1)]))):
        rows = [facts.row(order=order, setting="incremental", update_rule="exact", step=s, trained_day=0, day=1, day_position=0,
                          test_repetition=2, accuracy=0.25 * s, n_windows=10, hyperparameters='{"lam": 0.1}') for s in range(3)]
        store.write(UnitKey("P 1", group.name, "incremental", "rlsc"), rows)
    reads = []
    check = store_module.check_rows
    monkeypatch.setattr(store_module, "check_rows", lambda path, unit=None: reads.append(path.name) or check(path, unit))
    path, rows = store.consolidate_and_rows()
    assert sorted(reads) == sorted(p.name for p in store.parts.glob("*.csv"))  # each part once, no results.csv yet
    text = path.read_text()
    assert rows == store.rows() and len(rows) == 6
    assert store.consolidate() == path and path.read_text() == text


def test_a_row_is_checked_against_its_own_unit_whatever_was_checked_before(tmp_path):
    """The unit names of a row are cached per unit: a row of another unit in a part is still refused."""
    facts = StreamFacts("P01", "rlsc", 3, "frozen", "causal", 200.0, 50.0, 7)
    kw = dict(setting="batch", update_rule="none", step=0, trained_day=0, day=0, day_position=0, test_repetition=2, accuracy=0.5,
              n_windows=10, hyperparameters="{}")
    good, stray = facts.row(order="0-1", **kw), facts.row(order="1-0", **kw)
    path = tmp_path / UnitKey("P01", "0-1", "batch", "rlsc").filename()
    path.write_text(rows_to_csv([good, good]))
    assert len(check_rows(path, path.name)) == 2
    path.write_text(rows_to_csv([good, stray]))
    with pytest.raises(DataFormatError, match="line 3"):
        check_rows(path, path.name)
