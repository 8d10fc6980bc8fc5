"""Re-rooting the paths of a moved experiment folder, mending a state file a kill cut short,
resuming past a checkpoint deleted before the kill (salas_ray.tune_io)."""

import inspect
import json
import os
import shutil

import pytest

from salas_ray.tune_io.experiment import mend_for_restore
from salas_ray.tune_io.kill_safe import KillSafeRestore, checkpoint_index, later_checkpoints
from salas_ray.tune_io.relocation import (LOCATION, moved_roots, record_location, relocate_path, relocate_tree,
                                          relocate_tune_experiment, relocated)
from salas_ray.tune_io.state_repair import (drop_in_flight_decisions, repair_experiment_state, repair_search_state,
                                           repair_trial_results)


def test_the_moved_roots_drop_the_common_trailing_folders():
    assert moved_roots("/a/b/exp/search", "/c/exp/search") == ("/a/b", "/c")
    assert moved_roots("/a/exp/search", "/b/exp2/search") == ("/a/exp", "/b/exp2")  # renamed
    assert moved_roots("/a/x", "/b/y") == ("/a/x", "/b/y")
    old, new = moved_roots("/same/place", "/same/place")
    assert old == new  # nothing to re-root


def test_a_path_moves_only_from_inside_the_old_root_and_only_where_it_now_exists(tmp_path):
    (tmp_path / "new").mkdir()
    (tmp_path / "new" / "spaces.npz").write_bytes(b"")
    old, new = str(tmp_path / "old"), str(tmp_path / "new")
    assert relocate_path(os.path.join(old, "spaces.npz"), old, new) == os.path.join(new, "spaces.npz")
    assert relocate_path(os.path.join(old, "gone.npz"), old, new) == os.path.join(old, "gone.npz")
    assert relocate_path(os.path.join(old, "gone.npz"), old, new, must_exist=False) == os.path.join(new, "gone.npz")
    assert relocate_path("/elsewhere/spaces.npz", old, new) == "/elsewhere/spaces.npz"
    assert relocate_path(old + "2/spaces.npz", old, new) == old + "2/spaces.npz"  # a sibling, not inside
    assert relocate_path("relative.npz", old, new) == "relative.npz"


def test_a_config_tree_is_rewritten_where_it_names_moved_files(tmp_path):
    (tmp_path / "new" / "native").mkdir(parents=True)
    for name in ("latent_spaces.npz", "native/checkpoint_000001"):
        (tmp_path / "new" / name).write_bytes(b"")
    old, new = str(tmp_path / "old"), str(tmp_path / "new")
    config = {"seed": 3, "lr": 1e-3, "action_map": {"class": "x.Y", "path": f"{old}/latent_spaces.npz", "dim": 2},
              "restore_from": f"{old}/native/checkpoint_000001", "hiddens": [256, 256], "note": None}
    moved, changed = relocate_tree(config, [(old, new)])
    assert changed
    assert moved["action_map"] == {"class": "x.Y", "path": f"{new}/latent_spaces.npz", "dim": 2}
    assert moved["restore_from"] == f"{new}/native/checkpoint_000001"
    assert {k: moved[k] for k in ("seed", "lr", "hiddens", "note")} == {"seed": 3, "lr": 1e-3, "hiddens": [256, 256],
                                                                         "note": None}
    assert config["action_map"]["path"] == f"{old}/latent_spaces.npz"  # the original is not mutated
    same, changed = relocate_tree({"a": [1, "x"]}, [(old, new)])
    assert not changed


def _tune_state(tmp_path, where, spaces):
    """A Tune experiment folder as Tune leaves it: experiment_state-*.json with one trial's JSON state."""
    os.makedirs(where, exist_ok=True)
    trial = {"trial_id": "t1", "config": {"action_map": {"path": spaces, "dim": 2}, "seed": 0},
             "evaluated_params": {"action_map/path": spaces},
             "storage": {"_type": "CLOUDPICKLE_FALLBACK", "value": "8005"}}
    with open(os.path.join(where, "experiment_state-2026-12-14_00-00-00.json"), "w") as f:
        json.dump({"trial_data": [[json.dumps(trial, indent=2), "{}"]], "runner_data": {}, "stats": {}}, f)


def _saved_trial(where):
    with open(os.path.join(where, "experiment_state-2026-12-14_00-00-00.json")) as f:
        return json.loads(json.load(f)["trial_data"][0][0])


def test_a_moved_tune_experiment_has_its_saved_trial_paths_rerooted_and_remembers_every_place(tmp_path):
    a, b, c = (str(tmp_path / p / "exp" / "search") for p in "abc")
    spaces_a = str(tmp_path / "a" / "exp" / "latent_spaces.npz")
    record_location(a)
    _tune_state(tmp_path, a, spaces_a)
    assert relocate_tune_experiment(a) == []  # not moved: nothing to do
    assert _saved_trial(a)["config"]["action_map"]["path"] == spaces_a
    shutil.move(str(tmp_path / "a"), str(tmp_path / "b"))
    assert relocate_tune_experiment(b) == [(str(tmp_path / "a"), str(tmp_path / "b"))]
    assert not os.path.exists(str(tmp_path / "b" / "exp" / "latent_spaces.npz"))
    assert _saved_trial(b)["config"]["action_map"]["path"] == spaces_a  # no file there: left as it was
    shutil.move(str(tmp_path / "b"), str(tmp_path / "c"))
    (tmp_path / "c" / "exp" / "latent_spaces.npz").write_bytes(b"")
    relocate_tune_experiment(c)  # the saved configs still name a: every earlier place is mapped
    moved = str(tmp_path / "c" / "exp" / "latent_spaces.npz")
    trial = _saved_trial(c)
    assert trial["config"]["action_map"]["path"] == moved and trial["evaluated_params"]["action_map/path"] == moved
    assert trial["config"]["seed"] == 0 and trial["storage"] == {"_type": "CLOUDPICKLE_FALLBACK", "value": "8005"}
    with open(os.path.join(c, LOCATION)) as f:
        assert json.load(f)["places"] == [a, b, c]


def _state(path, trials):
    with open(path, "w") as f:
        json.dump({"trial_data": [[json.dumps({"trial_id": t}), "{}"] for t in trials]}, f)


def test_a_state_file_a_kill_cut_short_comes_back_from_tunes_staging_copy(tmp_path, monkeypatch):
    exp = tmp_path / "results" / "search"
    exp.mkdir(parents=True)
    name = "experiment_state-2026-12-14_12-43-24.json"
    (exp / name).write_text('{"trial_data": [["{\\"tri')  # the copy into the folder was cut short
    staging = tmp_path / "raytmp" / "ray" / "session_2026-12-14_12-28-46_1" / "artifacts" / "2026-12-14_12-43-24" / \
        "search" / "driver_artifacts"
    staging.mkdir(parents=True)
    _state(staging / name, ["a", "b", "c"])
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path / "raytmp"))
    assert repair_experiment_state(str(exp)) == [str(exp / name)]
    assert json.loads((exp / name).read_text()) == json.loads((staging / name).read_text())
    assert repair_experiment_state(str(exp)) == []  # whole now: nothing to do
    assert sorted(os.listdir(exp)) == [name]  # no temp file left


def _trial_rows(trial_id, iterations, pid=1):
    return "".join(json.dumps({"trial_id": trial_id, "training_iteration": i, "pid": pid}) + "\n" for i in iterations)


def test_result_rows_a_driver_kill_kept_from_the_folder_come_back_from_tunes_staging_copy(tmp_path, monkeypatch):
    """Issue 36's chaos run: Tune's synced state named native_seed1's checkpoint at iteration 1,
    but its result.json (copied file by file, after the state) never got that row: the restored
    trial went on from iteration 2, and the threshold lacked the step-400 median."""
    exp = tmp_path / "results" / "smoke" / "native_source"
    for trial in ("native_seed0", "native_seed1", "native_seed2"):
        (exp / trial).mkdir(parents=True)
    with open(exp / "experiment_state-2026-12-25_01-04-23.json", "w") as f:
        json.dump({"trial_data": [[json.dumps({"trial_id": f"1f0b4_0000{i}", "relative_logdir": f"native_seed{i}"}),
                                   "{}"] for i in range(3)]}, f)
    (exp / "native_seed0" / "result.json").write_text(_trial_rows("1f0b4_00000", [1]) + '{"trial_id": "1f0')  # torn
    # native_seed1: no result.json in the folder at all; native_seed2: all its rows are there
    (exp / "native_seed2" / "result.json").write_text(_trial_rows("1f0b4_00002", [1, 2]))
    sessions = tmp_path / "raytmp" / "ray"

    def staged(session, trial, text):
        folder = sessions / session / "artifacts" / "2026-12-25_01-04-22" / "native_source" / "driver_artifacts" / trial
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "result.json").write_text(text)
        return folder / "result.json"

    killed = "session_2026-12-25_01-04-13_1"
    staged(killed, "native_seed0", _trial_rows("1f0b4_00000", [1, 2, 3]) + '{"trial_id"')  # and a row half-written
    seed1 = staged(killed, "native_seed1", _trial_rows("1f0b4_00001", [1]))
    staged(killed, "native_seed2", _trial_rows("1f0b4_00002", [1]))  # older than the folder's: left alone
    # Another experiment's trial of the same name, written later (the suite runs many): not this trial
    other = staged("session_2026-12-25_02-00-00_2", "native_seed1", _trial_rows("9a9a9_00001", [1, 2, 3, 4]))
    os.utime(other, (seed1.stat().st_mtime + 60,) * 2)
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path / "raytmp"))
    assert repair_trial_results(str(exp)) == [str(exp / "native_seed0" / "result.json"),
                                              str(exp / "native_seed1" / "result.json")]
    assert (exp / "native_seed0" / "result.json").read_text() == _trial_rows("1f0b4_00000", [1, 2, 3])
    assert (exp / "native_seed1" / "result.json").read_text() == _trial_rows("1f0b4_00001", [1])
    assert (exp / "native_seed2" / "result.json").read_text() == _trial_rows("1f0b4_00002", [1, 2])
    assert repair_trial_results(str(exp)) == []  # nothing left to put back
    assert not [p for p in exp.rglob(".tmp-*")]  # written atomically
    # It runs before every restore
    (exp / "native_seed1" / "result.json").unlink()
    mend_for_restore(str(exp))
    assert (exp / "native_seed1" / "result.json").read_text() == _trial_rows("1f0b4_00001", [1])


def test_a_cut_short_state_file_without_a_copy_is_set_aside_for_the_previous_one(tmp_path, monkeypatch):
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path / "raytmp"))  # no staging copies there
    exp = tmp_path / "search"
    exp.mkdir()
    _state(exp / "experiment_state-2026-12-14_10-00-00.json", ["a"])
    (exp / "experiment_state-2026-12-14_11-00-00.json").write_text("")
    repair_experiment_state(str(exp))
    assert sorted(os.listdir(exp)) == ["experiment_state-2026-12-14_10-00-00.json",
                                       "experiment_state-2026-12-14_11-00-00.json.broken"]
    # The relocation that runs before every restore does the same and reads the rest.
    (exp / "experiment_state-2026-12-14_12-00-00.json").write_text("{")
    assert mend_for_restore(str(exp)) == []
    assert (exp / "experiment_state-2026-12-14_12-00-00.json.broken").exists()


def test_search_state_files_a_full_disk_cut_short_are_mended_or_set_aside(tmp_path, monkeypatch):
    """Tune's search algorithm state (its SearchGenerator's and the searcher's pickles), cut short
    by a full disk: restored from the complete staging copy where there is one, else set aside so
    that Tune restores the previous one. Seen: a restore failing on "pickle data was truncated"."""
    import ray.cloudpickle as cloudpickle

    from salas_ray.tune_io import state_repair

    # Only this test's staging folder (not this machine's Ray sessions', where a real run's copy
    # of the same name may be)
    monkeypatch.setattr(state_repair, "_ray_temp_roots", lambda: [str(tmp_path / "raytmp")])
    exp = tmp_path / "results" / "search"
    exp.mkdir(parents=True)
    gen, searcher, older = ("search_gen_state-2026-01-02_03-04-05.json", "searcher-state-2026-01-02_03-04-05.pkl",
                            "searcher-state-2026-01-02_02-00-00.pkl")
    whole = cloudpickle.dumps({"searcher": list(range(1000))})
    (exp / gen).write_bytes(whole[: len(whole) // 2])
    (exp / searcher).write_bytes(whole[:7])
    (exp / older).write_bytes(whole)
    staging = tmp_path / "raytmp" / "session_2026-01-02_03-04-00_1" / "artifacts" / "2026-01-02_03-04-04" / \
        "search" / "driver_artifacts"
    staging.mkdir(parents=True)
    (staging / gen).write_bytes(whole)
    assert repair_search_state(str(exp)) == [str(exp / gen), str(exp / searcher)]
    assert (exp / gen).read_bytes() == whole  # from the staging copy
    assert sorted(os.listdir(exp)) == [gen, older, searcher + ".broken"]  # no copy: set aside
    assert repair_search_state(str(exp)) == []


def test_no_complete_state_file_left_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path / "raytmp"))
    exp = tmp_path / "search"
    exp.mkdir()
    (exp / "experiment_state-2026-12-14_11-00-00.json").write_text("")
    with pytest.raises(RuntimeError, match=r"cut short by a kill and no complete copy is left.*Start the stage anew"):
        repair_experiment_state(str(exp))


def test_decisions_a_stopped_run_left_in_flight_are_dropped_before_a_restore(tmp_path, monkeypatch):
    """The full-disk run saved STOP for two search trials that were saving when it stopped;
    restored, Tune ended one of them after its first save, one iteration short of its budget."""
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path / "raytmp"))
    exp = tmp_path / "search"
    exp.mkdir()
    name = "experiment_state-2026-12-20_22-33-17.json"
    state = {"trial_data": [[json.dumps({"trial_id": "b5cdbcf8"}), "{}"]],
             "runner_data": {"_cached_trial_decisions": {"b5cdbcf8": "STOP", "2f36e84b": "STOP"},
                             "_queued_trial_decisions": {"25ad608c": "PAUSE"}, "_iteration": 412,
                             "_should_stop_experiment": False},
             "stats": {"start_time": 1797806000.5}}
    (exp / name).write_text(json.dumps(state))
    assert mend_for_restore(str(exp)) == []  # what runs before every restore
    after = json.loads((exp / name).read_text())
    assert after["runner_data"] == {**state["runner_data"], "_cached_trial_decisions": {}, "_queued_trial_decisions": {}}
    assert {k: v for k, v in after.items() if k != "runner_data"} == {k: v for k, v in state.items() if k != "runner_data"}
    assert drop_in_flight_decisions(str(exp)) == []  # nothing left to drop
    assert sorted(os.listdir(exp)) == [name]  # written in place, atomically: no temp file left


def test_tune_restores_its_controller_s_in_flight_decisions_from_the_saved_state():
    """Why the drop is needed: Tune's controller saves and restores these attributes (if a Ray
    upgrade stops saving them, this says the drop can go)."""
    from ray.tune.execution.tune_controller import TuneController
    from salas_ray.tune_io.state_repair import IN_FLIGHT_DECISIONS

    source = inspect.getsource(TuneController.__getstate__)
    assert all(name not in source for name in IN_FLIGHT_DECISIONS)  # not among the attributes it leaves out
    assert all(name in inspect.getsource(TuneController.__init__) for name in IN_FLIGHT_DECISIONS)


def test_a_deleted_checkpoint_is_succeeded_by_the_oldest_later_one_in_its_trial_folder(tmp_path):
    for name in ("checkpoint_000004", "checkpoint_000007", "checkpoint_000002", "result.json"):
        (tmp_path / name).mkdir()
    assert checkpoint_index(str(tmp_path / "checkpoint_000012")) == 12
    assert checkpoint_index(str(tmp_path / "result.json")) is None
    # the oldest later one is complete (Tune deleted the named one for it); the newest may be half-written
    assert later_checkpoints(os.listdir(tmp_path), 3) == ["checkpoint_000004", "checkpoint_000007"]
    assert later_checkpoints(os.listdir(tmp_path), 7) == []  # nothing later
    assert later_checkpoints([], 1) == []  # an empty (or missing: Tune lists it as empty) folder


@pytest.mark.slow
def test_a_trial_whose_saved_state_names_a_deleted_checkpoint_resumes_from_the_one_that_replaced_it(
        ray_session, tmp_path):
    """The kill race, staged: Tune's saved state names checkpoint_000001, which Tune deleted when
    the trial reported checkpoint_000002 (iteration 3), and the driver died before saving again."""
    from ray import tune

    fail_flag = tmp_path / "fail_at_iteration_3"
    fail_flag.write_text("")

    class Counter(KillSafeRestore, tune.Trainable):
        def setup(self, config):
            self.count = 0

        def step(self):
            if self.count == 2 and os.path.exists(config_flag):
                raise RuntimeError("stop here (the first run)")
            self.count += 1
            return {"count": self.count, "done": self.count >= 6}

        def save_checkpoint(self, checkpoint_dir):
            with open(os.path.join(checkpoint_dir, "count.json"), "w") as f:
                json.dump(self.count, f)

        def load_checkpoint(self, checkpoint_dir):
            with open(os.path.join(checkpoint_dir, "count.json")) as f:
                self.count = json.load(f)
            self._iteration = self.count

    config_flag = str(fail_flag)
    run = tune.RunConfig(name="race", storage_path=str(tmp_path), verbose=0,
                         checkpoint_config=tune.CheckpointConfig(checkpoint_frequency=1, num_to_keep=1))
    tune.Tuner(Counter, run_config=run).fit()
    (trial_dir,) = [p for p in (tmp_path / "race").iterdir() if p.is_dir()]
    assert sorted(p.name for p in trial_dir.glob("checkpoint_*")) == ["checkpoint_000001"]  # count 2, named
    # What the kill leaves: the named checkpoint gone, the one written after it (count 3) kept,
    # and a later one Tune never registered (cut short: no count.json).
    os.rename(trial_dir / "checkpoint_000001", trial_dir / "checkpoint_000002")
    (trial_dir / "checkpoint_000002" / "count.json").write_text("3")
    (trial_dir / "checkpoint_000009").mkdir()
    (trial_dir / "checkpoint_000009" / "half_written").write_text("")
    fail_flag.unlink()

    results = tune.Tuner.restore(str(tmp_path / "race"), trainable=Counter, resume_errored=True).fit()
    (result,) = results
    assert result.error is None
    assert result.metrics["count"] == 6 and result.metrics["training_iteration"] == 6
    counts = [json.loads(line)["count"] for line in (trial_dir / "result.json").read_text().splitlines()]
    assert counts == [1, 2, 4, 5, 6]  # went on from count 3, not from 2
    # The replacement took the named one's place (so Tune deleted it in turn), the unknown later
    # one is gone, and the checkpoints after the restore were numbered on from the named one.
    assert sorted(p.name for p in trial_dir.glob("checkpoint_*")) == ["checkpoint_000004"]
    assert result.checkpoint.path == str(trial_dir / "checkpoint_000004")


def test_every_salas_trainable_restores_past_a_deleted_checkpoint():
    from salas_ray.hyperparams.trainable import MultiSeedTD3
    from salas_ray.trainables import KillSafeTD3

    for trainable in (KillSafeTD3, MultiSeedTD3):  # the mixin must come before Tune's Trainable in the MRO
        assert trainable.restore is KillSafeRestore.restore


def test_only_a_checkpoint_of_the_trials_own_folder_is_mended(tmp_path):
    import pyarrow.fs
    from types import SimpleNamespace

    from ray import tune
    from ray.train._internal.session import _TrainingResult

    class Base:
        def restore(self, result):
            self.restored = result

    class Trainable(KillSafeRestore, Base):
        pass

    own, elsewhere = tmp_path / "trial", tmp_path / "other_trial"
    for folder in (own, elsewhere):
        (folder / "checkpoint_000005").mkdir(parents=True)
        (folder / "checkpoint_000005" / "state").write_text("step 5")
        (folder / "checkpoint_000008").mkdir()
    fs = pyarrow.fs.LocalFileSystem()

    def restore(path):
        t = Trainable()
        t._storage = SimpleNamespace(trial_fs_path=str(own), current_checkpoint_index=1)
        t.restore(_TrainingResult(checkpoint=tune.Checkpoint(str(path), fs), metrics={"training_iteration": 3}))
        return t.restored.checkpoint.path, t._storage.current_checkpoint_index

    def names(folder):
        return sorted(p.name for p in folder.iterdir())

    # A restore_path in another folder: left as it is, and not numbered from.
    assert restore(elsewhere / "checkpoint_000002") == (str(elsewhere / "checkpoint_000002"), 1)
    assert restore(elsewhere / "checkpoint_000005") == (str(elsewhere / "checkpoint_000005"), 1)
    assert names(elsewhere) == ["checkpoint_000005", "checkpoint_000008"]
    # This trial's own, gone: its replacement takes its place, the unknown later one goes.
    assert restore(own / "checkpoint_000002") == (str(own / "checkpoint_000002"), 2)
    assert names(own) == ["checkpoint_000002"]
    assert (own / "checkpoint_000002" / "state").read_text() == "step 5"
    # There: checkpoints after it are deleted (Tune would write its next ones into them).
    (own / "checkpoint_000003").mkdir()
    assert restore(own / "checkpoint_000002") == (str(own / "checkpoint_000002"), 2)
    assert names(own) == ["checkpoint_000002"]
    # Gone with nothing after it: left for Tune's own error.
    assert restore(own / "checkpoint_000007") == (str(own / "checkpoint_000007"), 1)
    assert names(own) == ["checkpoint_000002"]


def test_a_moved_experiment_finds_its_latent_spaces(tmp_path):
    checkpoint = tmp_path / "moved" / "target_latent" / "latent2_seed1000" / "checkpoint_000001"
    checkpoint.mkdir(parents=True)
    (tmp_path / "moved" / "latent_spaces.npz").write_bytes(b"x")
    old = "/where/it/was/reproduce_rt4/latent_spaces.npz"
    assert relocated(old, str(checkpoint)) == str(tmp_path / "moved" / "latent_spaces.npz")
    here = tmp_path / "elsewhere.npz"
    here.write_bytes(b"x")
    assert relocated(str(here), str(checkpoint)) == str(here)  # an existing path is left alone
    assert relocated("/nowhere/else.npz", str(checkpoint)) == "/nowhere/else.npz"  # not found: as given


class _FakeTuner:
    def __init__(self, label, calls):
        self.label, self.calls = label, calls

    def fit(self):
        self.calls.append(("fit", self.label))
        return self.label


def test_fit_experiment_starts_a_new_experiment_and_records_where(tmp_path):
    from salas_ray.tune_io.experiment import fit_experiment

    calls = []
    path = tmp_path / "stage"
    assert fit_experiment(str(path), object, lambda: _FakeTuner("new", calls)) == "new"
    assert calls == [("fit", "new")]
    assert json.loads((path / LOCATION).read_text())["places"] == [str(path)]
    with pytest.raises(FileNotFoundError, match="no Tune experiment to resume"):
        fit_experiment(str(tmp_path / "none"), object, None)


def test_fit_experiment_writes_nothing_when_the_new_tuner_refuses_its_input(tmp_path):
    from salas_ray.tune_io.experiment import fit_experiment

    def refuse():
        raise ValueError("bad input")

    with pytest.raises(ValueError, match="bad input"):
        fit_experiment(str(tmp_path / "stage"), object, refuse)
    assert not (tmp_path / "stage").exists()


def test_fit_experiment_mends_and_restores_a_stopped_one_inside_the_resume_context(tmp_path, monkeypatch):
    import contextlib

    from ray import tune

    from salas_ray.tune_io import experiment

    calls = []
    monkeypatch.setattr(tune.Tuner, "can_restore", staticmethod(lambda path: True))
    monkeypatch.setattr(experiment, "mend_for_restore", lambda path: calls.append(("mend", path)))

    def restore(path, trainable, resume_unfinished, resume_errored, param_space):
        calls.append(("restore", path, trainable, resume_unfinished, resume_errored, param_space))
        return _FakeTuner("restored", calls)

    monkeypatch.setattr(tune.Tuner, "restore", staticmethod(restore))

    @contextlib.contextmanager
    def resuming(path):
        calls.append(("enter", path))
        yield
        calls.append(("exit", path))

    path = str(tmp_path / "stage")
    result = experiment.fit_experiment(path, "Trainable", lambda: pytest.fail("a restorable one is never started anew"),
                                       resume_errored=False, param_space={"a": 1}, while_resuming=resuming)
    assert result == "restored"
    assert calls == [("mend", path), ("restore", path, "Trainable", True, False, {"a": 1}), ("enter", path),
                     ("fit", "restored"), ("exit", path)]


def _checkpoint(folder, files):
    for name, data in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    return folder


def test_a_checkpoint_is_whole_only_when_its_files_match_its_manifest(tmp_path):
    from salas_ray.tune_io.checkpoint_manifest import MANIFEST, is_whole, write_manifest

    ckpt = _checkpoint(tmp_path / "checkpoint_000003", {"algorithm_state.pkl": b"x" * 100, "learner/state.pkl": b"yy"})
    write_manifest(str(ckpt))
    assert (ckpt / MANIFEST).exists() and is_whole(str(ckpt))
    (ckpt / "learner" / "state.pkl").write_bytes(b"y")  # a copy cut short
    assert not is_whole(str(ckpt))
    (ckpt / "learner" / "state.pkl").unlink()  # a file never copied
    assert not is_whole(str(ckpt))
    (ckpt / MANIFEST).write_text('{"files": {"algor')  # the manifest itself cut short
    assert not is_whole(str(ckpt))
    bare = _checkpoint(tmp_path / "checkpoint_000001", {"a.pkl": b"1"})  # no manifest: not a SALAS trainable's
    assert is_whole(str(bare))
    (bare / "b.pkl").write_bytes(b"")  # ... unless a file in it is empty
    assert not is_whole(str(bare))


def test_the_latest_checkpoint_of_a_trial_is_its_newest_whole_one(tmp_path):
    from salas_ray.tune_io.checkpoint_manifest import write_manifest
    from salas_ray.tune_io.trial_folders import latest_checkpoint

    trial = tmp_path / "latent1_seed1"
    for index in (0, 1):
        write_manifest(str(_checkpoint(trial / f"checkpoint_00000{index}", {"state.pkl": b"s" * 10})))
    (trial / "checkpoint_000001" / "state.pkl").write_bytes(b"")  # the disk filled while Tune copied it
    assert latest_checkpoint(str(trial)) == str(trial / "checkpoint_000000")


def test_every_checkpoint_a_salas_trainable_saves_ends_with_its_manifest(tmp_path):
    from ray import tune

    from salas_ray.tune_io.checkpoint_manifest import MANIFEST, checkpoint_result, is_whole

    class Base(tune.Trainable):
        def save_checkpoint(self, checkpoint_dir):
            with open(os.path.join(checkpoint_dir, "state.pkl"), "wb") as f:
                f.write(b"state")

    class Trainable(KillSafeRestore, Base):
        pass

    folder = tmp_path / "local"
    folder.mkdir()
    trainable = object.__new__(Trainable)
    trainable._last_result = {"env_runners": {"num_env_steps_sampled_lifetime": 1500}, "done": False, "note": "x"}
    Trainable.save_checkpoint(trainable, str(folder))
    assert json.loads((folder / MANIFEST).read_text())["files"] == {"state.pkl": 5} and is_whole(str(folder))
    # the steps it holds, even if the result.json line of them is lost
    assert checkpoint_result(str(folder)) == {"env_runners/num_env_steps_sampled_lifetime": 1500}


def test_damage_finds_a_file_whose_bytes_changed_but_not_its_size(tmp_path):
    from salas_ray.tune_io.checkpoint_manifest import damage, is_whole, write_manifest

    ckpt = _checkpoint(tmp_path / "checkpoint_000002", {"replay.npz": b"a" * 1000, "learner/state.pkl": b"w" * 10})
    write_manifest(str(ckpt))
    assert damage(str(ckpt)) is None
    (ckpt / "replay.npz").write_bytes(b"a" * 500 + b"b" + b"a" * 499)  # one byte garbled, same size
    assert is_whole(str(ckpt))  # the cheap check cannot see it ...
    assert "replay.npz has other bytes" in damage(str(ckpt))  # ... the CRC does
    (ckpt / "learner" / "state.pkl").write_bytes(b"w")
    assert "learner/state.pkl has 1 bytes, not the 10" in damage(str(ckpt))
    (ckpt / "learner" / "state.pkl").unlink()
    assert damage(str(ckpt)) == "learner/state.pkl is missing"
    assert damage(str(_checkpoint(tmp_path / "bare", {"a.pkl": b"1"}))) is None  # no manifest: nothing to check


def _restoring_trainable(trial_folder):
    """A KillSafeRestore trainable, built without Tune, whose base `restore` records its calls."""
    from types import SimpleNamespace

    class Base:
        def restore(self, checkpoint_path):
            self.restored_from = checkpoint_path.checkpoint.path

    class Trainable(KillSafeRestore, Base):
        pass

    trainable = Trainable()
    trainable.restored_from = None
    trainable._storage = SimpleNamespace(trial_fs_path=str(trial_folder), current_checkpoint_index=0)
    return trainable


def test_a_damaged_checkpoint_of_the_trial_is_not_restored_from_and_the_trial_starts_afresh(tmp_path, caplog):
    from ray import tune
    from ray.train._internal.session import _TrainingResult

    from salas_ray.tune_io.checkpoint_manifest import write_manifest

    trial = tmp_path / "native_seed0"
    ckpt = _checkpoint(trial / "checkpoint_000004", {"state.pkl": b"state" * 20})
    write_manifest(str(ckpt))
    result = _TrainingResult(checkpoint=tune.Checkpoint(str(ckpt)), metrics={"training_iteration": 40})

    intact = _restoring_trainable(trial)
    intact.restore(result)
    assert intact.restored_from == str(ckpt)

    (ckpt / "state.pkl").write_bytes(b"STATE" * 20)
    damaged = _restoring_trainable(trial)
    with caplog.at_level("WARNING", logger="salas_ray.tune_io.kill_safe"):
        damaged.restore(result)
    assert damaged.restored_from is None  # nothing loaded: the trial runs from its seeded setup()
    assert "checkpoint_000004 is damaged (state.pkl has other bytes" in caplog.text
    assert "starts again from its seed" in caplog.text


def _rows(path, rows, tail=b""):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"".join(json.dumps(r).encode() + b"\n" if isinstance(r, dict) else r for r in rows) + tail)


def _row(iteration, every=100):
    return {"training_iteration": iteration, "env_runners": {"num_env_steps_sampled_lifetime": iteration * every},
            "evaluation": {"env_steps_sampled_lifetime_at_evaluation": iteration * every,
                           "env_runners": {"episode_return_mean": -float(iteration)}}}


def test_a_torn_result_line_is_skipped_and_the_row_glued_to_it_kept(tmp_path, caplog):
    from salas_ray.tune_io.trial_folders import read_trial

    trial = tmp_path / "native_seed0"
    # A driver killed mid-write left iteration 3's row torn, without its newline; the restored
    # trial (from iteration 2's checkpoint) reported 3 and 4 again, 3 glued to the torn line.
    torn = json.dumps(_row(3))[:40].encode()
    _rows(trial / "result.json", [_row(1), _row(2), torn + json.dumps(_row(3)).encode() + b"\n", _row(4)])
    with caplog.at_level("WARNING", logger="salas_ray.tune_io.trial_folders"):
        record = read_trial(str(trial), {})
    assert record.damage is None and record.steps.tolist() == [100, 200, 300, 400]
    assert record.returns.tolist() == [-1.0, -2.0, -3.0, -4.0]
    assert "skipped corrupt line(s) 3" in caplog.text and "reported those iterations again" in caplog.text
    # A last line still being written (no newline yet) is no corruption at all.
    _rows(trial / "result.json", [_row(1), _row(2)], tail=torn)
    record = read_trial(str(trial), {})
    assert record.damage is None and record.steps.tolist() == [100, 200]


def test_result_rows_lost_for_good_make_the_trial_damaged(tmp_path):
    from salas_ray.tune_io.trial_folders import read_trial

    trial = tmp_path / "native_seed0"
    _rows(trial / "result.json", [_row(1), b'{"training_iteration": 2, "garbage\n', _row(3), _row(4)])
    record = read_trial(str(trial), {})
    assert "result.json lacks the results of iteration(s) 2 (corrupt line(s) 2)" in record.damage
    assert record.steps.tolist() == [100, 300, 400]  # what is there, for `salas status`; the pipeline refuses it


def test_lost_first_rows_make_the_trial_damaged_unless_it_continues_another_run(tmp_path):
    """Rows lost before the first one on disk (issue 36's chaos run, when no staging copy is left to
    put them back) are lost rows too; a trial that continues another run's checkpoint
    (`restore_from`) begins past iteration 1 by design."""
    from salas_ray.tune_io.trial_folders import read_trial

    trial = tmp_path / "native_seed1"
    _rows(trial / "result.json", [_row(2), _row(3), _row(4)])
    (trial / "params.json").write_text(json.dumps({"seed": 1}))
    assert "result.json lacks the results of iteration(s) 1," in read_trial(str(trial), {}).damage
    (trial / "params.json").write_text(json.dumps({"seed": 1, "restore_from": "/x/latent2_seed1/checkpoint_000000"}))
    record = read_trial(str(trial), {})
    assert record.damage is None and record.steps.tolist() == [200, 300, 400]


def test_a_lost_last_row_is_taken_from_the_checkpoint_that_holds_it(tmp_path, caplog):
    from salas_ray.tune_io.checkpoint_manifest import write_manifest
    from salas_ray.tune_io.trial_folders import read_trial

    trial = tmp_path / "native_seed0"
    # The trial ended at iteration 3 with a checkpoint; its last row never reached the disk whole.
    _rows(trial / "result.json", [_row(1), _row(2), b'{"training_iteration": 3, "env_r\n'])
    write_manifest(str(_checkpoint(trial / "checkpoint_000000", {"state.pkl": b"s"})), _row(3))
    with caplog.at_level("WARNING", logger="salas_ray.tune_io.trial_folders"):
        record = read_trial(str(trial), {})
    assert record.damage is None
    assert record.steps.tolist() == [100, 200, 300] and record.returns.tolist() == [-1.0, -2.0, -3.0]
    assert "the row of iteration 3 is not in" in caplog.text and "manifest of checkpoint_000000" in caplog.text


def test_the_pipeline_refuses_a_damaged_trial_and_a_damaged_checkpoint(tmp_path):
    from salas_ray.pipeline.trials import StageFailed, intact, require_finished
    from salas_ray.tune_io.checkpoint_manifest import write_manifest
    from salas_ray.tune_io.trial_folders import read_trial

    trial = tmp_path / "native_seed0"
    _rows(trial / "result.json", [_row(1), b"garbage\n", _row(3)])
    with pytest.raises(StageFailed, match=r"native-source: .*result.json lacks the results of iteration\(s\) 2.*"
                                          r"Restore the file from a copy, or run the experiment again under another --name"):
        require_finished("native-source", [read_trial(str(trial), {})], 300, 1)
    ckpt = _checkpoint(trial / "checkpoint_000000", {"state.pkl": b"abc"})
    write_manifest(str(ckpt))
    assert intact(str(ckpt)) == str(ckpt)
    (ckpt / "state.pkl").write_bytes(b"abd")
    with pytest.raises(StageFailed, match=r"checkpoint_000000 is damaged: state.pkl has other bytes .* only checkpoint"):
        intact(str(ckpt))
