"""The C++ example (examples/cpp): built against the wheel's libtorch, it streams like Python.

The same ``controller.pt`` and the same recorded blocks, with a reset at every clip start,
go through ``stream_controller`` and through ``torch.jit.load`` in Python: every tick's raw
and voted decision must be identical and the printed scores within 1e-5.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from deltacl.data.synthetic import SyntheticDelta
from deltacl.export.build import controller_from_checkpoint, manifest_path, save_controller
from deltacl.learners import RFRLSC
from deltacl.scenarios.days import DaysScenario
from deltacl.scenarios.runner import StudyConfig, run_study
from deltacl.signal.chain import SignalChain

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "cpp"
SMALL = dict(n_days=3, fs=1000.0, repetition_s=0.5, n_repetitions=4)
CHAIN = SignalChain(mode="causal", band_high=450.0)
TIMEOUT = 300


def _compiler() -> str | None:
    candidates = [os.environ.get("CXX", "")] + ["c++", "g++", "clang++"]
    return next((shutil.which(c) for c in candidates if c and shutil.which(c)), None)


def _torch_cmake_prefix() -> Path | None:
    prefix = Path(torch.utils.cmake_prefix_path)
    return prefix if (prefix / "Torch" / "TorchConfig.cmake").is_file() else None


def _skip_reason() -> str:
    if shutil.which("cmake") is None:
        return "cmake not found on PATH (needed to build examples/cpp)"
    if _compiler() is None:
        return "no C++ compiler found (CXX, c++, g++ or clang++) to build examples/cpp"
    if _torch_cmake_prefix() is None:
        return f"this torch install ships no TorchConfig.cmake under {torch.utils.cmake_prefix_path}"
    return ""


needs_cpp = pytest.mark.skipif(bool(_skip_reason()), reason=_skip_reason() or "C++ toolchain available")


def _load_writer():
    """examples/cpp/write_blocks.py is a script, not a package module: import it by path."""
    spec = importlib.util.spec_from_file_location("write_blocks", EXAMPLE / "write_blocks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


blocks_io = _load_writer()


def _run(cmd: list[str], **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT, **kwargs)


@pytest.fixture(scope="module")
def binary(tmp_path_factory) -> Path:
    """Configure + build examples/cpp (Release, -j2); the build time is printed with -s."""
    build = tmp_path_factory.mktemp("cpp_build")
    started = time.perf_counter()
    configure = _run(["cmake", "-S", str(EXAMPLE), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release", f"-DCMAKE_PREFIX_PATH={_torch_cmake_prefix()}"])
    assert configure.returncode == 0, f"cmake configure failed:\n{configure.stdout[-4000:]}\n{configure.stderr[-4000:]}"
    compiled = _run(["cmake", "--build", str(build), "--config", "Release", "-j2"])
    assert compiled.returncode == 0, f"cmake build failed:\n{compiled.stdout[-4000:]}\n{compiled.stderr[-4000:]}"
    print(f"\nexamples/cpp built in {time.perf_counter() - started:.1f} s")
    exe = build / "stream_controller"
    assert exe.is_file()
    return exe


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A small causal run's float32 controller and one recorded day as a DCLB file.

    Returns ``(controller.pt, blocks.dclb, clip length = reset period, ticks per window)``.
    """
    root = tmp_path_factory.mktemp("cpp_export")
    dataset = SyntheticDelta(cache_dir=root / "cache", **SMALL)
    run_dir = root / "run"
    run_study(dataset, CHAIN, lambda: RFRLSC(lam=0.01, gamma=0.5, n_features=96, seed=2), DaysScenario(), run_dir, StudyConfig(learner_cls=RFRLSC, progress=False))
    controller = controller_from_checkpoint(run_dir / "checkpoints" / "P01__0-1-2__incremental.pt", n_vote=5, dtype=torch.float32)
    path = save_controller(controller, root / "controller.pt")
    day = dataset.load_subject("P01")[2]
    lengths = {stop - start for start, stop in day.runs()}
    assert len(lengths) == 1, "the resets below assume clips of one length"
    clip = lengths.pop()
    assert clip % controller.hop == 0
    blocks = blocks_io.write_blocks(root / "day.dclb", day.emg.numpy())
    return path, blocks, clip, controller.window // controller.hop


def _faults_line(stdout: str) -> tuple[int, int]:
    """``(n_faults, n_fault_ticks)`` from the final ``# faults: ...`` comment."""
    line = [l for l in stdout.splitlines() if l.startswith("# faults: n_faults")][-1].split()
    return int(line[3]), int(line[8])


def parse_ticks(stdout: str) -> list[tuple[int, int, int, str, list[float]]]:
    """``(tick, raw, gesture, name, scores)`` per non-comment line of stream_controller."""
    rows = []
    for line in stdout.splitlines():
        if not line or line.startswith("#"):
            continue
        tick, raw, gesture, name, *scores = line.split()
        rows.append((int(tick), int(raw), int(gesture), name, [float(s) for s in scores]))
    return rows


def stream_python(path: Path, samples: np.ndarray, reset_every: int) -> list[tuple[int, int, torch.Tensor]]:
    """The same stream through torch.jit.load in Python: ``(raw, gesture, scores)`` per tick."""
    controller = torch.jit.load(str(path))
    hop = controller.hop
    emg = torch.from_numpy(samples)
    controller.reset()
    out = []
    for tick in range(samples.shape[0] // hop):
        if tick * hop % reset_every == 0:
            controller.reset()
        gesture, raw, scores = controller.step(emg[tick * hop : (tick + 1) * hop])
        out.append((raw, gesture, scores))
    return out


@needs_cpp
def test_cpp_stream_matches_python(binary, exported):
    path, blocks, clip, ticks_per_window = exported
    names = list(torch.jit.load(str(path)).class_names)
    result = _run([str(binary), str(path), str(blocks), "--reset-every", str(clip)])
    assert result.returncode == 0, result.stderr
    rows = parse_ticks(result.stdout)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the C++ program
    try:
        expected = stream_python(path, blocks_io.read_blocks(blocks), clip)
    finally:
        torch.set_num_threads(threads)
    assert [r[0] for r in rows] == list(range(len(expected)))
    decided = 0
    worst = 0.0
    for (tick, raw, gesture, name, scores), (raw_py, gesture_py, scores_py) in zip(rows, expected):
        assert (raw, gesture) == (raw_py, gesture_py), f"tick {tick}"
        if raw < 0:
            assert name == "-" and scores == [] and scores_py.numel() == 0
            continue
        decided += 1
        assert name == names[gesture]
        got, want = np.array(scores), scores_py.double().numpy()
        assert got.shape == want.shape
        finite = np.isfinite(want)
        assert np.array_equal(np.isfinite(got), finite) and np.all(got[~finite] == want[~finite]), f"tick {tick}"
        worst = max(worst, float(np.abs(got[finite] - want[finite]).max(initial=0.0)))
    assert worst < 1e-5
    n_clips = blocks_io.read_blocks(blocks).shape[0] // clip
    assert decided == len(expected) - n_clips * (ticks_per_window - 1)  # each clip first fills its window


@needs_cpp
def test_cpp_rejects_a_block_file_with_the_wrong_channel_count(binary, exported, tmp_path):
    path, _, _, _ = exported
    bad = blocks_io.write_blocks(tmp_path / "bad.dclb", np.zeros((200, 32), dtype=np.float32))
    result = _run([str(binary), str(path), str(bad)])
    assert result.returncode != 0
    assert "has 32 channels but the controller" in result.stderr and "built for 64 channels" in result.stderr


@needs_cpp
def test_cpp_rejects_a_reset_period_off_the_hop_and_a_foreign_file(binary, exported, tmp_path):
    path, blocks, _, _ = exported
    result = _run([str(binary), str(path), str(blocks), "--reset-every", "70"])
    assert result.returncode != 0 and "not a multiple of the controller's hop (50 samples)" in result.stderr
    junk = tmp_path / "junk.dclb"
    junk.write_bytes(b"NOPE" + bytes(12))
    result = _run([str(binary), str(path), str(junk)])
    assert result.returncode != 0 and "not a DCLB block file" in result.stderr


def test_block_file_round_trip_and_layout(tmp_path):
    samples = np.arange(12, dtype=np.float64).reshape(4, 3) / 7
    path = blocks_io.write_blocks(tmp_path / "x.dclb", samples)
    raw = path.read_bytes()
    assert raw[:4] == b"DCLB" and np.frombuffer(raw[4:16], dtype="<u4").tolist() == [4, 3, 0]
    assert len(raw) == 16 + 4 * 12
    assert np.array_equal(blocks_io.read_blocks(path), samples.astype(np.float32))
    with pytest.raises(ValueError, match="n_samples, n_channels"):
        blocks_io.write_blocks(tmp_path / "y.dclb", np.zeros(5))


@needs_cpp
def test_cpp_faulty_stream_holds_counts_and_falls_back_to_rest_like_python(binary, exported, tmp_path):
    """NaN / Inf burst / 1e30 every 2 s: C++ == Python on every tick, the counter printed, rest while faulted."""
    path, blocks, clip, ticks_per_window = exported
    samples, faulted = blocks_io.inject_faults(blocks_io.read_blocks(blocks), every=2000)
    faulty = blocks_io.write_blocks(tmp_path / "faulty.dclb", samples, allow_faults=True)
    result = _run([str(binary), str(path), str(faulty)])
    assert result.returncode == 0, result.stderr
    rows = parse_ticks(result.stdout)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        expected = stream_python(path, blocks_io.read_blocks(faulty), reset_every=10**12)
    finally:
        torch.set_num_threads(threads)
    assert [(r[1], r[2]) for r in rows] == [(raw, gesture) for raw, gesture, _ in expected]
    worst = max(float(np.abs(np.array(r[4]) - s.double().numpy()).max()) for r, (_, _, s) in zip(rows, expected) if r[1] >= 0)
    assert worst < 1e-5
    hop = 50
    window_ticks = {s // hop + k for s, _ in faulted for k in range(ticks_per_window)}
    assert all(rows[t][1] == rows[t][2] == 0 and rows[t][3] == "rest" for t in window_ticks if t < len(rows))
    assert all(np.isfinite(r[4]).all() for r in rows if r[1] >= 0)
    assert _faults_line(result.stdout) == (len(faulted), len(window_ticks))
    assert sum(l.startswith("# tick ") and ": fault," in l for l in result.stdout.splitlines()) == len({s // hop for s, _ in faulted})


@needs_cpp
def test_cpp_verifies_the_manifest_before_loading(binary, exported, tmp_path):
    path, blocks, _, _ = exported
    ok = _run([str(binary), str(path), str(blocks)])
    assert ok.returncode == 0 and f"# manifest ok: sha256 {hashlib.sha256(path.read_bytes()).hexdigest()}" in ok.stdout  # the C++ sha256 == hashlib
    tampered = tmp_path / "controller.pt"
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0x10
    tampered.write_bytes(bytes(data))
    manifest_path(tampered).write_bytes(manifest_path(path).read_bytes())
    result = _run([str(binary), str(tampered), str(blocks)])
    assert result.returncode != 0 and "does not match its manifest" in result.stderr and result.stdout == ""
    manifest_path(tampered).unlink()
    result = _run([str(binary), str(tampered), str(blocks)])
    assert result.returncode != 0 and "manifest.json: the manifest written beside the controller" in result.stderr and "is missing" in result.stderr
    tampered.write_bytes(path.read_bytes())  # the genuine bytes, no manifest: only with --no-verify
    result = _run([str(binary), str(tampered), str(blocks), "--no-verify"])
    assert result.returncode == 0 and "WITHOUT verifying its manifest" in result.stderr
    assert parse_ticks(result.stdout) == parse_ticks(ok.stdout)


def test_fault_injection_for_the_block_file(tmp_path):
    samples, faulted = blocks_io.inject_faults(np.ones((1200, 6)), every=600, burst=5)
    assert len(faulted) == 2 * (1 + 15 + 1)
    assert np.isnan(samples[100, 0]) and np.isinf(samples[300:305, 1:4]).all() and samples[500, 4] == np.float32(1e30)
    with pytest.raises(ValueError, match="finite"):
        blocks_io.write_blocks(tmp_path / "x.dclb", samples)
    back = blocks_io.read_blocks(blocks_io.write_blocks(tmp_path / "x.dclb", samples, allow_faults=True))
    assert np.array_equal(back, samples, equal_nan=True)
