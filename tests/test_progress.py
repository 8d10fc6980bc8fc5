"""Progress and ETA (salas_ray.pipeline.progress, `salas status`): pure functions over synthetic folders."""

import json
import os

import pytest
import yaml

from salas_ray.cli import main
from salas_ray.pipeline import load_config
from salas_ray.pipeline.plan import stage_costs
from salas_ray.pipeline.progress import duration, format_progress, progress, reporting, search_state

from tests.helpers import ROOT
from tests.synthetic import make_experiment

SMOKE = os.path.join(ROOT, "tune_configs", "smoke.yaml")
T0 = 1_000_000.0


def _trial(root, folder, name, steps, start, rate, every=500, torn=False):
    """A trial folder whose rows come every `every` env steps at `rate` env steps/s from `start`."""
    path = os.path.join(root, folder, name)
    os.makedirs(path, exist_ok=True)
    with open(os.path.join(path, "result.json"), "w") as f:
        for i, step in enumerate(range(every, steps + 1, every), start=1):
            row = {"training_iteration": i, "time_total_s": step / rate, "timestamp": start + step / rate,
                   "env_runners": {"num_env_steps_sampled_lifetime": step, "num_env_steps_sampled": every},
                   "evaluation": {"env_runners": {"num_env_steps_sampled": 200}},
                   "timers": {"evaluation_iteration": 0.25}}  # evaluations at 800 steps/s
            f.write(json.dumps(row) + "\n")
        if torn:
            f.write('{"training_iteration": 99, "env_runners": {"num_env_st')


def _smoke_folder(tmp_path, done=(), walls=None, search_log=None):
    """An experiment folder of smoke.yaml with `done` stages marked done in summary.json."""
    exp = load_config(SMOKE, [f"storage_path={tmp_path}"])
    root = exp.experiment_dir
    os.makedirs(root, exist_ok=True)
    with open(os.path.join(root, "config.yaml"), "w") as f:
        yaml.safe_dump(exp.to_dict(), f)
    walls = walls or {}
    with open(os.path.join(root, "summary.json"), "w") as f:
        json.dump({"stages": {s: {"done": True, "last_run_wall_s": walls.get(s, 0.0),
                                  "wall_s_total": walls.get(s, 0.0)} for s in done}}, f)
    if search_log is not None:
        os.makedirs(os.path.join(root, "search"), exist_ok=True)
        with open(os.path.join(root, "search", "search_log.jsonl"), "w") as f:
            f.writelines(line + "\n" for line in search_log)
    return exp, root


@pytest.fixture(scope="module")
def costs():
    return stage_costs(load_config(SMOKE), decide_at=0.5)  # the figures below: decisions at 750 of 1500


def test_nothing_started_is_all_waiting_with_no_eta(tmp_path, costs):
    exp, root = _smoke_folder(tmp_path)
    p = progress(root, exp, now=T0, costs=costs)
    assert [r.state for r in p.stages] == ["waiting"] * 9
    assert p.eta_s is None and p.rate is None and not p.done
    assert [r.planned for r in p.stages if r.stage in ("native-source", "search", "target")] == [6000, 3000, 14500]


def test_the_eta_is_steps_left_over_the_rate_plus_a_start_up_per_batch(tmp_path, costs):
    """native-source done in 40 s: 2 trials x 3000 steps at 200 steps/s each, together (15 s of
    training, 400 steps/s in all) after 25 s of start-up; the search's first dim half trained."""
    exp, root = _smoke_folder(tmp_path, done=("native-source", "random-baseline", "action-dataset", "latent-spaces",
                                               "threshold"),
                              walls={"native-source": 40.0, "random-baseline": 10.0, "action-dataset": 4.0,
                                     "latent-spaces": 3.0, "threshold": 1.0})
    for seed in (0, 1):
        _trial(root, "native_source", f"native_seed{seed}", 3000, T0, 200.0)
        _trial(root, "search", f"latent2_seed{seed}", 500, T0 + 100, 200.0, torn=seed == 1)  # a torn last line
    p = progress(root, exp, now=T0 + 110, costs=costs)
    by = {r.stage: r for r in p.stages}
    assert by["native-source"].state == "done" and by["search"].state == "stopped"  # no driver holds the folder
    assert by["search"].done_steps == 1000 and by["search"].started_batches == 1
    assert p.rate == pytest.approx(7000 / (15 + 2.5))  # every batch's steps over its wall span
    assert p.startup_s == pytest.approx(40 - 15)  # native-source's wall less its training
    R, O = p.rate, p.startup_s
    assert by["search"].eta_s == pytest.approx((3000 - 1000) / R + (2 - 1) * O)  # 2 dims at most on K = [1, 2, 4]
    assert by["target"].eta_s == pytest.approx(14500 / R + 6 * O)  # 3 agents, 2 fine-tuned, the continuation
    # A fixed cost, what the two rollout stages done took beyond their steps at the evaluations'
    # rate (800/s), and its own steps at that rate.
    assert by["sweeps"].eta_s == pytest.approx(((10 - 1000 / 800) + (4 - 400 / 800)) / 2 + 3200 / 800)
    assert by["report"].eta_s == pytest.approx(2.0)  # as long as latent-spaces and threshold on average
    assert p.eta_s == pytest.approx(sum(by[s].eta_s for s in ("search", "target", "sweeps", "report")))
    text = "\n".join(format_progress(p))
    assert "1,000 / 3,000 env steps (33%; at most 6,000)" in text and "experiment ETA" in text


def test_a_stage_past_its_expected_steps_counts_down_to_its_upper_bound(tmp_path, costs):
    exp, root = _smoke_folder(tmp_path, done=("native-source",), walls={"native-source": 40.0})
    for seed in (0, 1):
        _trial(root, "native_source", f"native_seed{seed}", 3000, T0, 200.0)
        _trial(root, "search", f"latent2_seed{seed}", 1500, T0 + 100, 200.0)
        _trial(root, "search", f"latent1_seed{seed}", 1000, T0 + 120, 200.0)
    by = {r.stage: r for r in progress(root, exp, now=T0 + 130, costs=costs).stages}
    assert by["search"].done_steps == 5000 > by["search"].planned
    p = progress(root, exp, now=T0 + 130, costs=costs)
    assert by["search"].eta_s == pytest.approx((6000 - 5000) / p.rate)  # both batches started: no start-up left


def test_a_continued_trial_counts_only_the_steps_it_added(tmp_path, costs):
    exp, root = _smoke_folder(tmp_path)
    path = os.path.join(root, "latent_source_full", "latent1_seed0")
    os.makedirs(path)
    with open(os.path.join(path, "result.json"), "w") as f:  # restored at 1000, two iterations of 500 more
        for i, step in enumerate((1500, 2000), start=1):
            f.write(json.dumps({"time_total_s": i, "timestamp": T0 + i, "env_runners": {
                "num_env_steps_sampled_lifetime": step, "num_env_steps_sampled": 500}}) + "\n")
    by = {r.stage: r for r in progress(root, exp, now=T0 + 5, costs=costs).stages}
    assert by["target"].done_steps == 1000


def test_done_when_every_stage_is(tmp_path):
    root = make_experiment(str(tmp_path))  # every stage but report marked done
    exp = load_config(SMOKE, [f"storage_path={tmp_path}", "name=synthetic", "stages=[native-source, search]"])
    p = progress(root, exp)
    assert p.done and p.eta_s == 0 and "all stages done" in "\n".join(format_progress(p))


def test_the_search_bracket_and_decisions_from_its_log(tmp_path):
    log = [json.dumps({"event": "suggested", "dim": 2, "seed": 0}),
           json.dumps({"event": "step", "dim": 2, "lo": 0, "hi": 2, "lo_after": 0, "hi_after": 1, "t": 1000.0,
                       "t_native": 3000.0, "beats_native": True, "decision": "left", "decided_early": True}),
           json.dumps({"event": "suggested", "dim": 1, "seed": 0}),
           '{"event": "step", "dim": 1, "lo"']  # a line being written
    exp, root = _smoke_folder(tmp_path, search_log=log)
    s = search_state(root, [1, 2, 4])
    assert (s["lo_dim"], s["hi_dim"], s["current"], s["result"]) == (1, 2, [1], None)
    assert [d["dim"] for d in s["decisions"]] == [2]
    text = "\n".join(format_progress(progress(root, exp)))
    assert "search bracket [1, 2], current dim 1; 1 decision(s)" in text and "dim 2: t = 1,000" in text


def test_duration():
    assert [duration(x) for x in (None, 0, 59.6, 61, 3600 + 120)] == ["?", "0s", "1m00s", "1m01s", "1h02m"]


def test_status_prints_progress_and_watch_ends_when_done(tmp_path, capsys):
    root = make_experiment(str(tmp_path), stages=("native-source", "random-baseline"), torn_line=True)
    assert main(["status", root]) == 0
    out = capsys.readouterr().out
    assert "native-source    done" in out and "search           waiting" in out and "native_seed0" in out
    exp_all = make_experiment(str(tmp_path), name="all")
    with open(os.path.join(exp_all, "config.yaml")) as f:
        config = yaml.safe_load(f)
    config["stages"] = ["native-source", "search"]
    with open(os.path.join(exp_all, "config.yaml"), "w") as f:
        yaml.safe_dump(config, f)
    assert main(["status", exp_all, "--watch", "0.01"]) == 0  # done: one drawing, then exit
    assert "all stages done" in capsys.readouterr().out
    assert main(["status", str(tmp_path)]) == 2


def test_watch_exits_cleanly_on_ctrl_c(tmp_path, capsys, monkeypatch):
    root = make_experiment(str(tmp_path), stages=("native-source",))

    def interrupt(seconds):
        raise KeyboardInterrupt

    monkeypatch.setattr("time.sleep", interrupt)
    assert main(["status", root, "--watch"]) == 0
    assert "native-source" in capsys.readouterr().out


def test_the_run_reporter_prints_at_the_end_and_never_raises(tmp_path, monkeypatch):
    exp, root = _smoke_folder(tmp_path)
    _trial(root, "native_source", "native_seed0", 1000, T0, 200.0)
    lines = []
    with reporting(exp, "native-source", lines.append, every=0.01):
        pass
    assert len(lines) >= 1 and lines[-1].startswith("[salas] native-source") and "1,000 / 6,000" in lines[-1]
    lines.clear()
    with reporting(exp, "threshold", lines.append, every=0.01):  # no training: no line
        pass
    assert lines == []

    def broken(*args, **kwargs):
        raise RuntimeError("a folder mid-write")

    monkeypatch.setattr("salas_ray.pipeline.progress.progress", broken)
    with reporting(exp, "native-source", lines.append, every=0.001):
        pass
    assert lines == []


def test_a_live_first_stage_measures_its_own_start_up(tmp_path, costs):
    """Before any training stage is done, the start-up is the running stage's own: from its start
    (summary.json's last write) to its first trial's first step; a live driver makes it running."""
    import socket

    exp, root = _smoke_folder(tmp_path)
    with open(os.path.join(root, ".salas.lock.json"), "w") as f:
        json.dump({"host": socket.gethostname(), "pid": os.getpid(), "since": T0 - 30}, f)
    os.utime(os.path.join(root, "summary.json"), (T0 - 20, T0 - 20))
    for seed in (0, 1):
        _trial(root, "native_source", f"native_seed{seed}", 1000, T0, 200.0)
    p = progress(root, exp, now=T0 + 6, costs=costs)
    assert p.driver_alive and p.stages[0].state == "running" and p.startup_s == pytest.approx(20.0)
    assert p.stages[0].eta_s == pytest.approx(4000 / p.rate)  # its one batch has started
    assert p.eta_at_least and p.eta_s == pytest.approx(sum(r.eta_s for r in p.stages if r.eta_s is not None))
