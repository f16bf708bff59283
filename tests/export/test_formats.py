"""The torch.export and AOTInductor controllers: the TorchScript controller's parity, for each format.

One causal run (the ``trained`` fixture of test_controller) exported in every format: a whole
synthetic day streamed block by block gives the offline pipeline's decisions and the
TorchScript controller's, scores within 1e-5 (float32); a faulty stream gives the
TorchScript controller's decisions and counters; the on-device update equals the Python
learner to 1e-8. ``aoti`` compiles C++ (~30-60 s per package): those tests are slow.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import torch

from deltacl.errors import DataFormatError
from deltacl.export.build import controller_from_checkpoint, load_controller, manifest_path, save_controller
from deltacl.export.formats import ExportedController, ExportError, cxx_compiler, load_exported, save_exported
from deltacl.export.program import STREAM_STATE, UpdateProgram, export_programs
from deltacl.scenarios.experiences import DaySplits
from test_controller import CHAIN, offline, reference_vote, stream_decisions, trained  # noqa: F401 - the fixture

FORMATS = ["export", pytest.param("aoti", marks=pytest.mark.slow)]


@pytest.fixture(scope="module")
def packages(trained, tmp_path_factory):  # noqa: F811
    """``{format: path}``: the TorchScript controller, and the others built lazily (aoti by the CLI)."""
    run_dir, _, ckpt = trained
    root = tmp_path_factory.mktemp("formats")
    built = {"torchscript": save_controller(controller_from_checkpoint(ckpt), root / "controller.pt", ckpt)}

    def get(fmt: str):
        if fmt not in built:
            out = root / f"controller_{fmt}.pt2"
            if fmt == "aoti":  # through the CLI, as a user would
                result = subprocess.run([sys.executable, "-m", "deltacl.export", str(run_dir), "--format", "aoti", "--out", str(out)],
                                        capture_output=True, text=True, timeout=600)
                assert result.returncode == 0, result.stderr[-3000:]
                assert "controller written to" in result.stdout and "(aoti," in result.stdout
            else:
                save_exported(controller_from_checkpoint(ckpt), out, fmt, ckpt)
            built[fmt] = out
        return built[fmt]

    return get


def faulty_day(day_emg: torch.Tensor, hop: int) -> torch.Tensor:
    """A copy with a NaN, an Inf burst over 3 channels, a 1e30 sample, and a fault in the very first block."""
    emg = day_emg.clone()
    emg[7, 5] = float("nan")  # before any good sample of channel 5: held from the block's first good one
    for k, start in enumerate(range(1000, emg.shape[0] - 200, 1500)):
        kind = k % 3
        if kind == 0:
            emg[start, 0] = float("nan")
        elif kind == 1:
            emg[start : start + 10, 1:4] = float("inf")
        else:
            emg[start, 4] = 1e30
    return emg


def stream(controller, emg: torch.Tensor, reset_every: int):
    out = []
    for tick in range(emg.shape[0] // controller.hop):
        if tick * controller.hop % reset_every == 0:
            controller.reset()
        out.append(controller.step(emg[tick * controller.hop : (tick + 1) * controller.hop]))
    return out


@pytest.mark.parametrize("fmt", FORMATS)
def test_streaming_a_day_matches_offline_and_torchscript(trained, packages, fmt):  # noqa: F811
    _, dataset, ckpt = trained
    controller = load_exported(packages(fmt), fs=1000.0, n_channels=64)
    assert isinstance(controller, ExportedController) and controller.export_format == fmt
    day = dataset.load_subject("P01")[2]
    raw, voted, scores = stream_decisions(controller, day)
    _, preds, ref_scores, feats = offline(ckpt, day)
    assert raw.shape == preds.shape == (len(feats),)
    assert torch.equal(raw, preds)  # every decision identical to the offline pipeline
    assert float((scores.double() - ref_scores).abs().max()) < 1e-5
    ts_raw, ts_voted, ts_scores = stream_decisions(load_controller(packages("torchscript")), day)
    assert torch.equal(raw, ts_raw) and torch.equal(voted, ts_voted)
    assert float((scores - ts_scores).abs().max()) < 1e-5
    firsts = []
    for seg in day.segments():
        n = (seg.length - controller.window) // controller.hop + 1
        firsts += [True] + [False] * (n - 1)
    assert voted.tolist() == reference_vote(raw.tolist(), firsts, 5)


@pytest.mark.parametrize("fmt", FORMATS)
def test_faulty_stream_gives_the_torchscript_decisions_and_counters(trained, packages, fmt):  # noqa: F811
    _, dataset, _ = trained
    day = dataset.load_subject("P01")[2]
    ts, other = load_controller(packages("torchscript")), load_exported(packages(fmt))
    emg = faulty_day(day.emg, ts.hop)
    clip = day.runs()[0][1] - day.runs()[0][0]
    want, got = stream(ts, emg, clip), stream(other, emg, clip)
    assert [(g, r) for g, r, _ in got] == [(g, r) for g, r, _ in want]
    decided = [(a, b) for (_, r, a), (_, _, b) in zip(want, got) if r >= 0]
    assert max(float((a - b).abs().max()) for a, b in decided) < 1e-5
    assert all(bool(torch.isfinite(b[torch.isfinite(a)]).all()) for a, b in decided)
    assert (other.n_faults, other.n_fault_ticks) == (ts.n_faults, ts.n_fault_ticks) and ts.n_faults > 10
    assert sum(r == 0 for _, r, _ in got) > 0


@pytest.mark.parametrize("fmt", FORMATS)
def test_device_update_equals_the_python_learner_and_changes_the_next_tick(trained, packages, fmt):  # noqa: F811
    _, dataset, ckpt = trained
    controller = load_exported(packages(fmt))
    ts = load_controller(packages("torchscript"))
    model, *_ = offline(ckpt, dataset.load_subject("P01")[0])
    day = DaySplits.from_windows(CHAIN.features(dataset.load_subject("P01")[1]), 2, 7)
    stats = day.stats("calibration")
    cal = day.windows.select(day.calibration_mask)
    for c in (controller, ts):
        c.calibrate(cal.features)
        c.update(cal.features, cal.labels)
    assert torch.equal(controller.norm_min64, stats.minimum)
    model.update(stats.apply(cal.features), cal.labels)
    assert float((controller.weights64[:, model.classes] - model.weights).abs().max()) < 1e-8
    assert float((torch.triu(controller.factor) - model.factor).abs().max()) < 1e-8
    # the step reads the updated model: the same day streams like the updated TorchScript controller
    test_day = dataset.load_subject("P01")[2]
    raw, _, scores = stream_decisions(controller, test_day)
    ts_raw, _, ts_scores = stream_decisions(ts, test_day)
    assert torch.equal(raw, ts_raw) and float((scores - ts_scores).abs().max()) < 1e-5


@pytest.mark.parametrize("fmt", FORMATS)
def test_refused_daily_input_changes_nothing(trained, packages, fmt):  # noqa: F811
    _, dataset, _ = trained
    controller = load_exported(packages(fmt))
    before = {k: v.clone() for k, v in controller.state.items()}
    feats = CHAIN.features(dataset.load_subject("P01")[1]).features[:40].clone()
    labels = torch.zeros(40, dtype=torch.int64)
    bad = feats.clone()
    bad[3, 2] = float("nan")
    with pytest.raises(ValueError, match=r"Controller.update: 1 RMS values are NaN or infinite, the first in window 3; nothing was changed"):
        controller.update(bad, labels)
    with pytest.raises(ValueError, match=r"expected integer labels"):
        controller.update(feats, labels.float())
    with pytest.raises(ValueError, match=r"Controller.calibrate: expected raw RMS windows in \[0, fault_limit"):
        controller.calibrate(-feats)
    # the program itself refuses what a C++ caller could pass unchecked, and changes nothing
    assert int(controller._programs["update"](feats.double(), torch.full((40,), 99, dtype=torch.int64))) == 3
    assert int(controller._programs["calibrate"](bad.double())) == 1
    assert all(torch.equal(before[k], v) for k, v in controller.state.items())


def test_exported_programs_pass_the_verifier_with_no_graph_breaks(trained):  # noqa: F811
    _, _, ckpt = trained
    controller = controller_from_checkpoint(ckpt)
    programs = export_programs(controller, strict=True)  # strict: dynamo traces the whole step, no graph break
    step = programs["step"]
    step.validate()
    mutated = set(step.graph_signature.buffers_to_mutate.values())
    assert {f"s.{n}" for n in STREAM_STATE} <= mutated and {"c.filter_state", "c.block_power", "c.votes", "c.held"} <= mutated
    assert not any(n.op == "call_module" for n in step.graph.nodes)
    assert set(programs["update"].graph_signature.buffers_to_mutate.values()) >= {"c.factor", "c.targets", "c.weights64", "c.seen"}
    assert controller.n_faults == 0 and not controller.started  # exporting never runs the caller's controller


def test_program_update_equals_the_controller_bit_for_bit(trained):  # noqa: F811
    _, dataset, ckpt = trained
    ts, program = controller_from_checkpoint(ckpt), UpdateProgram(controller_from_checkpoint(ckpt))
    feats = CHAIN.features(dataset.load_subject("P01")[1])
    ts.update(feats.features, feats.labels)
    assert int(program(feats.features.double(), feats.labels)) == 0
    for name in ("factor", "targets", "weights64", "weights", "seen"):
        assert torch.equal(getattr(ts, name), getattr(program.c, name)), name


@pytest.mark.parametrize("fmt", ["torchscript", "export", pytest.param("aoti", marks=pytest.mark.slow)])
def test_manifest_is_the_same_for_every_format_and_checked_on_load(packages, fmt, tmp_path):
    path = packages(fmt)
    record = json.loads(manifest_path(path).read_text())
    reference = json.loads(manifest_path(packages("torchscript")).read_text())
    same = {k: v for k, v in record.items() if k not in ("sha256", "size_bytes", "file", "export_format")}
    assert same == {k: v for k, v in reference.items() if k not in ("sha256", "size_bytes", "file", "export_format")}
    assert record["export_format"] == fmt and {"sha256", "fs", "n_channels", "class_names", "config_hash", "deltacl_version"} <= set(record)
    with pytest.raises(DataFormatError, match="fs.*2000.0 Hz.*1000.0 Hz"):
        load_exported(path, fs=2000.0)
    with pytest.raises(DataFormatError, match="n_channels.*32 channels.*64"):
        load_exported(path, n_channels=32)
    tampered = tmp_path / path.name
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    tampered.write_bytes(bytes(data))
    manifest_path(tampered).write_bytes(manifest_path(path).read_bytes())
    with pytest.raises(DataFormatError, match="sha256.*the file changed after export"):
        load_exported(tampered)
    if fmt != "torchscript":
        with pytest.raises(DataFormatError, match="export_format.*load_exported"):
            load_controller(path)


def test_export_cli_writes_a_pt2_package(trained, tmp_path):  # noqa: F811
    run_dir, _, _ = trained
    out = tmp_path / "c.pt2"
    result = subprocess.run([sys.executable, "-m", "deltacl.export", str(run_dir), "--format", "export", "--out", str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "(export," in result.stdout and "warning" not in result.stderr
    assert load_exported(out, fs=1000.0, n_channels=64).export_format == "export"


def test_aoti_without_a_compiler_is_one_clear_line(trained, tmp_path):  # noqa: F811
    import torch._inductor.config as inductor_config

    with inductor_config.patch({"cpp.cxx": ("/nonexistent/bin/c++",)}):
        with pytest.raises(ExportError, match=r"--format aoti needs a C\+\+ compiler") as info:
            cxx_compiler()
        assert "\n" not in str(info.value)
        with pytest.raises(ExportError, match=r"needs a C\+\+ compiler"):
            save_exported(controller_from_checkpoint(trained[2]), tmp_path / "c.pt2", "aoti")
    assert not (tmp_path / "c.pt2").exists()


def test_an_op_aoti_cannot_compile_is_one_clear_line(trained, tmp_path, monkeypatch):  # noqa: F811
    def refuse(*args, **kwargs):
        raise RuntimeError("aten.some_op.default: no lowering and no C shim\n  (long inductor trace)")

    monkeypatch.setattr(torch._inductor, "aot_compile", refuse)
    with pytest.raises(ExportError, match=r"AOTInductor could not compile the controller's 'step' program \(RuntimeError: aten.some_op.default: no lowering and no C shim\)$"):
        save_exported(controller_from_checkpoint(trained[2]), tmp_path / "c.pt2", "aoti")
    assert not (tmp_path / "c.pt2").exists()


def test_wrong_block_shape_fails_clearly(packages):
    controller = load_exported(packages("export"))
    with pytest.raises(ValueError, match=r"expected a block of shape \(hop, channels\) = \(50, 64\), got \(50, 32\)"):
        controller.step(torch.zeros(50, 32))
