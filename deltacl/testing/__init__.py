"""The reliability harness: QA of deltacl, kept out of the product modules.

What it measures, one module each (every one is used by ``tests/reliability/`` and by the
README's table, ``python -m deltacl.reliability [--quick]``, so both measure the same thing):

* :mod:`~deltacl.testing.fixtures`: tiny valid files of every format (DELTA, folder, flexemg)
  and byte damage (truncate, garble);
* :mod:`~deltacl.testing.faults`: **bad input**: the fault table (:data:`FAULTS`, one module
  per loader: :mod:`~deltacl.testing.bad_delta`, :mod:`~deltacl.testing.bad_flexemg`,
  :mod:`~deltacl.testing.bad_folder`; the case type in :mod:`~deltacl.testing.fault_case`) and
  :func:`run_fault`: each case must give one DeltaclError naming the file and the field;
* :mod:`~deltacl.testing.fuzz`: **fuzzing**: valid files mutated at random; the only outcomes
  allowed are valid recordings or a DeltaclError;
* :mod:`~deltacl.testing.numerics`: ``learn_one`` streams against the batch solution and the
  conditioning of the factor under forgetting;
* :mod:`~deltacl.testing.interrupt`: **interrupted work**: SIGKILL at seeded random points
  and resume, corrupted result files, checkpoints loaded with ``weights_only=True``;
* :mod:`~deltacl.testing.controller` and :mod:`~deltacl.testing.controller_files`: the
  exported controller under sensor faults and bad calibrations; tampered controller files and
  untrusted checkpoint / kpca files;
* :mod:`~deltacl.testing.runs`: run-folder and config-value cases through the application
  (:mod:`~deltacl.testing.app_runs`, :mod:`~deltacl.testing.run_folder`,
  :mod:`~deltacl.testing.config_values`);
* :mod:`~deltacl.testing.table` and :mod:`~deltacl.testing.__main__`: the command.

The names below are the harness's API in one namespace (``from deltacl import testing``);
each lives in the module its section names.
"""

from deltacl.testing.controller import (
    CONTROLLER_OUTCOMES,
    CTRL_CH,
    CTRL_CLASSES,
    CTRL_FS,
    CTRL_M,
    Streamed,
    calibration_cases,
    compare_fault_stream,
    controller_checkpoint,
    controller_emg,
    controller_state,
    excluded_ticks,
    fault_window_ticks,
    inject_faults,
    refusal_outcome,
    same_state,
    stream_controller,
    stream_fault_cases,
    stream_fault_outcome,
)
from deltacl.testing.controller_files import evil_code_ran, file_outcome, tampered_controller_cases, untrusted_file_cases, write_evil_controller
from deltacl.testing.fault_case import Built, Fault, raised_cleanly
from deltacl.testing.faults import FAULTS, Outcome, run_fault, run_faults
from deltacl.testing.fixtures import (
    CH,
    CLASSES,
    FLEX_GESTURES,
    FLEX_ROWS,
    FLEX_T,
    FS,
    MAINS,
    N_DAYS,
    REPS,
    ROWS,
    chain,
    delta_dataset,
    delta_matrix,
    flex_dataset,
    flex_p,
    flex_raw,
    flex_trial_path,
    folder_arrays,
    folder_dataset,
    folder_meta,
    garble,
    h5_data_offset,
    truncate,
    write_delta_study,
    write_flex_study,
    write_flex_trial,
    write_folder_day,
    write_folder_study,
    write_h5,
)
from deltacl.testing.fuzz import FUZZ_KINDS, fuzz_bytes, fuzz_folder_fields, fuzz_labels, fuzz_template, load_outcome, mutate_bytes, run_fuzz
from deltacl.testing.interrupt import SWEEP, SWEEP_UNITS, checkpoints_load, compare_rows, corrupt_and_rerun, corruptions, kill_and_resume, run_sweep, sweep
from deltacl.testing.numerics import forgetting_condition, one_thread, stream_data, stream_vs_batch
