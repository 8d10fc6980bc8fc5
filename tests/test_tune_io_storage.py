"""tune_io.storage: a full disk recognised in an error, a trial folder, Tune's log lines."""

import errno
import json
import logging
import os

from salas_ray.tune_io.storage import (StorageFull, is_storage_error, storage_errors_in_one_line,
                                       storage_failed_trials, trial_failed_for_storage)


def test_a_storage_error_is_recognised_anywhere_in_the_chain():
    assert is_storage_error(OSError(errno.ENOSPC, "No space left on device"))
    assert is_storage_error(OSError("[Errno 28] Error writing bytes to file"))  # pyarrow's, without errno
    try:
        try:
            raise OSError(errno.EDQUOT, "Disk quota exceeded")
        except OSError:
            raise EOFError("Ran out of input")  # what Tune raises reading the error file it could not write
    except EOFError as err:
        assert is_storage_error(err)
    assert not is_storage_error(ValueError("NaN in the critic loss"))
    assert not is_storage_error(OSError(errno.EACCES, "Permission denied"))


def test_storage_full_says_where_how_much_is_free_and_what_to_do(tmp_path):
    message = str(StorageFull(str(tmp_path / "not" / "made" / "yet")))
    assert message.startswith(f"storage full at {tmp_path}/not/made/yet (")
    assert message.endswith(" free); free space and rerun the same command")


def _trial(experiment, name, error_text, status):
    folder = experiment / name
    folder.mkdir(parents=True)
    if error_text is not None:
        (folder / "error.txt").write_text(error_text)
    return json.dumps({"relative_logdir": name, "status": status}), json.dumps({"num_failures": 1})


def test_the_trials_the_full_disk_ended_are_found_by_their_last_failure(tmp_path, monkeypatch):
    from salas_ray.tune_io import state_repair

    # Tune's staging copies of error.txt: none here (not this machine's Ray sessions' copies)
    monkeypatch.setattr(state_repair, "_ray_temp_roots", lambda: [str(tmp_path / "raytmp")])
    experiment = tmp_path / "search"
    rows = [
        _trial(experiment, "latent1_seed0", "Failure # 1 (occurred at t)\nOSError: [Errno 28] No space left on device\n",
               "ERROR"),
        _trial(experiment, "latent1_seed1", "", "ERROR"),  # Tune could not even write its error: the disk
        _trial(experiment, "latent2_seed0", "Failure # 1 (occurred at t)\n[Errno 28] No space left on device\n"
                                            "Failure # 2 (occurred at u)\nValueError: bad config\n", "ERROR"),
        _trial(experiment, "latent2_seed1", "Failure # 1 (occurred at t)\nNo space left on device\n", "TERMINATED"),
    ]
    (experiment / "experiment_state-2026-12-17_10-00-00.json").write_text(json.dumps({"trial_data": rows}))
    assert storage_failed_trials(str(experiment)) == ["latent1_seed0", "latent1_seed1"]  # retried ones finished
    assert not trial_failed_for_storage(str(experiment / "latent2_seed0"))  # its last failure was another
    assert storage_failed_trials(str(tmp_path / "none")) == []
    # Of a run started after those errors were written: none is its own (an earlier run's full
    # disk must not be blamed for a later run's other failure).
    for name in ("latent1_seed0", "latent1_seed1"):
        os.utime(experiment / name / "error.txt", (1_000_000, 1_000_000))
    assert storage_failed_trials(str(experiment), since=2_000_000) == []
    assert storage_failed_trials(str(experiment), since=500_000) == ["latent1_seed0", "latent1_seed1"]


def test_tunes_log_lines_about_a_full_disk_come_without_their_traceback(caplog):
    log = logging.getLogger("ray.tune.execution.tune_controller")
    with storage_errors_in_one_line(), caplog.at_level(logging.ERROR):
        try:
            raise OSError(errno.ENOSPC, "No space left on device")
        except OSError:
            log.exception("Trial task failed for trial %s", "latent1_seed0")
        try:
            raise ValueError("NaN")
        except ValueError:
            log.exception("Trial task failed for trial %s", "latent1_seed1")
    disk, other = caplog.records
    assert disk.getMessage() == ("Trial task failed for trial latent1_seed0: the disk is full (the run stops; "
                                 "rerun it once there is space)") and disk.exc_info is None
    assert other.exc_info is not None  # every other error keeps its traceback
    assert not log.filters  # the filter goes with the run
