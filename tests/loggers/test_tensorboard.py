"""The TensorBoard logger: what a stream writes, read back with TensorBoard's own reader."""

import subprocess
import sys

import numpy as np
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from deltacl.loggers.tensorboard import TensorBoardLogger, matrix_image
from deltacl.metrics import AccuracyMatrix


def test_stream_writes_scalars_image_and_table(tmp_path):
    values = np.array([[0.9, 0.5, np.nan], [0.8, 0.95, 0.6], [0.7, 0.9, 1.0]])
    logger = TensorBoardLogger(tmp_path)
    logger.log_stream("rlsc", "incremental", "P01", "0-1-2", AccuracyMatrix.from_array(values, chance=1 / 7), [0, 1, 2])
    logger.close()
    events = EventAccumulator(str(tmp_path / "tensorboard"), size_guidance={"images": 0, "tensors": 0, "scalars": 0})
    events.Reload()
    tag = "rlsc/incremental/P01/0-1-2"
    scalars = [e.value for e in events.Scalars(f"accuracy/{tag}")]
    assert np.allclose(scalars, [0.9, 0.95, 1.0])  # per-day accuracy: the diagonal
    (image,) = events.Images(f"matrix/{tag}")
    assert (image.height, image.width) == (3 * 24, 3 * 24)
    text = events.Tensors(f"matrix/{tag}/text_summary")[0].tensor_proto.string_val[0].decode()
    assert "| 2 | 0.800 | 0.950 | 0.600 |" in text and "| 1 | 0.900 | 0.500 | - |" in text


def test_colours_are_monotone_in_accuracy():
    ramp = matrix_image(np.linspace(0.0, 1.0, 11)[None, :], cell=1)[0].astype(int)
    brightness = ramp.sum(axis=1)
    assert (np.diff(brightness) > 0).all()


def test_a_run_of_the_logger_does_not_import_matplotlib(tmp_path):
    code = (
        "import sys, numpy as np\n"
        "from deltacl.loggers.tensorboard import TensorBoardLogger\n"
        "from deltacl.metrics import AccuracyMatrix\n"
        f"logger = TensorBoardLogger({str(tmp_path)!r})\n"
        "logger.log_stream('rlsc', 'batch', 'P01', '0-1', AccuracyMatrix.from_array(np.eye(2), chance=0.5), [0, 1])\n"
        "logger.close()\n"
        "print('matplotlib' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
