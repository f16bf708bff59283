"""examples/cpp/stream_aoti: the AOTInductor package streamed from C++ agrees with Python on every tick.

The same causal run exported as TorchScript and as ``--format aoti``; one recorded day (and a
copy with injected faults) as a DCLB block file, a reset at every clip start. ``stream_aoti``
(AOTIModelPackageLoader, no TorchScript) must give every tick's raw and voted decision of
the TorchScript controller in Python, scores within 1e-5, and the same fault counters.
Compiling the package and the program takes about a minute: slow.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from deltacl.export.build import controller_from_checkpoint, manifest_path, save_controller
from deltacl.export.formats import save_exported
from test_controller import trained  # noqa: F401 - the fixture
from test_cpp import _run, binary, blocks_io, needs_cpp, parse_ticks, stream_python  # noqa: F401 - binary is a fixture

pytestmark = [needs_cpp, pytest.mark.slow]


@pytest.fixture(scope="module")
def aoti_exported(trained, binary, tmp_path_factory):  # noqa: F811
    """``(stream_aoti, controller.pt2, controller.pt, day.dclb, clip length)``."""
    _, dataset, ckpt = trained
    root = tmp_path_factory.mktemp("cpp_aoti")
    package = save_exported(controller_from_checkpoint(ckpt), root / "controller.pt2", "aoti", ckpt)
    scripted = save_controller(controller_from_checkpoint(ckpt), root / "controller.pt", ckpt)
    day = dataset.load_subject("P01")[2]
    clip = day.runs()[0][1] - day.runs()[0][0]
    blocks = blocks_io.write_blocks(root / "day.dclb", day.emg.numpy())
    exe = binary.parent / "stream_aoti"
    assert exe.is_file(), "examples/cpp/CMakeLists.txt builds stream_aoti"
    return exe, package, scripted, blocks, clip


def _agree(rows, expected) -> float:
    assert [r[0] for r in rows] == list(range(len(expected)))
    worst = 0.0
    for (tick, raw, gesture, _, scores), (raw_py, gesture_py, scores_py) in zip(rows, expected):
        assert (raw, gesture) == (raw_py, gesture_py), f"tick {tick}"
        if raw < 0:
            assert scores == []
            continue
        got, want = np.array(scores), scores_py.double().numpy()
        finite = np.isfinite(want)
        assert np.array_equal(np.isfinite(got), finite), f"tick {tick}"
        worst = max(worst, float(np.abs(got[finite] - want[finite]).max(initial=0.0)))
    return worst


def _python(path, samples, reset_every):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return stream_python(path, samples, reset_every)
    finally:
        torch.set_num_threads(threads)


def test_cpp_aoti_stream_matches_python(aoti_exported):
    exe, package, scripted, blocks, clip = aoti_exported
    result = _run([str(exe), str(package), str(blocks), "--reset-every", str(clip)])
    assert result.returncode == 0, result.stderr
    assert "# manifest ok: sha256" in result.stdout and "(aoti)" in result.stdout
    rows = parse_ticks(result.stdout)
    assert _agree(rows, _python(scripted, blocks_io.read_blocks(blocks), clip)) < 1e-5
    assert sum(r[1] >= 0 for r in rows) > 100


def test_cpp_aoti_faulty_stream_matches_python(aoti_exported, tmp_path):
    exe, package, scripted, blocks, _ = aoti_exported
    samples, faulted = blocks_io.inject_faults(blocks_io.read_blocks(blocks), every=2000)
    faulty = blocks_io.write_blocks(tmp_path / "faulty.dclb", samples, allow_faults=True)
    result = _run([str(exe), str(package), str(faulty)])
    assert result.returncode == 0, result.stderr
    rows = parse_ticks(result.stdout)
    assert _agree(rows, _python(scripted, blocks_io.read_blocks(faulty), 10**12)) < 1e-5
    line = [l for l in result.stdout.splitlines() if l.startswith("# faults: n_faults")][-1].split()
    controller = torch.jit.load(str(scripted))
    emg = torch.from_numpy(blocks_io.read_blocks(faulty))
    controller.reset()
    for tick in range(emg.shape[0] // controller.hop):
        controller.step(emg[tick * controller.hop : (tick + 1) * controller.hop])
    assert (int(line[3]), int(line[8])) == (controller.n_faults, controller.n_fault_ticks) and controller.n_faults == len(faulted)


def test_cpp_aoti_refuses_a_tampered_package_and_another_channel_count(aoti_exported, tmp_path):
    exe, package, _, blocks, _ = aoti_exported
    bad = blocks_io.write_blocks(tmp_path / "bad.dclb", np.zeros((200, 32), dtype=np.float32))
    result = _run([str(exe), str(package), str(bad)])
    assert result.returncode != 0 and "has 32 channels but the controller" in result.stderr and "built for 64 channels" in result.stderr
    tampered = tmp_path / "controller.pt2"
    data = bytearray(package.read_bytes())
    data[len(data) // 2] ^= 0x10
    tampered.write_bytes(bytes(data))
    manifest_path(tampered).write_bytes(manifest_path(package).read_bytes())
    result = _run([str(exe), str(tampered), str(blocks)])
    assert result.returncode != 0 and "does not match its manifest" in result.stderr and result.stdout == ""
