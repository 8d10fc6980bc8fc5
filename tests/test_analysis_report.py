"""Figures, report.md and `salas report` on synthetic experiments: full, half-finished and empty."""

import math
import os
import re

import pytest

from salas_ray.analysis import load as L
from salas_ray.analysis import plots, stats
from salas_ray.analysis.report import write_report as write_report_only
from salas_ray.pipeline.stage_table import stage_files


def write_report(path, **kwargs):
    """The report as the pipeline and `salas report` write it: with the stage table's files."""
    return write_report_only(path, stages=stage_files(), **kwargs)
from tests.synthetic import make_experiment
from salas_ray.cli import main

PNG = b"\x89PNG\r\n\x1a\n"


def _read(path):
    with open(path) as f:
        return f.read()


def _assert_figure(paths):
    png, pdf = paths
    assert png.endswith(".png") and pdf.endswith(".pdf")
    with open(png, "rb") as f:
        assert f.read(8) == PNG
    with open(pdf, "rb") as f:
        assert f.read(5) == b"%PDF-"
    assert os.path.getsize(png) > 5_000 and os.path.getsize(pdf) > 1_000
    assert not [n for n in os.listdir(os.path.dirname(png)) if n.startswith(".tmp-")]  # atomic writes left nothing


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    return make_experiment(str(tmp_path_factory.mktemp("full")))


@pytest.fixture(scope="module")
def full_report(full):
    return write_report(full, n_boot=200)


def test_every_figure_is_drawn(full, tmp_path):
    df = L.load(full)
    th = L.load_threshold(full)
    source = df[df["physics"] == "source"]
    _assert_figure(plots.training_curves(source, str(tmp_path / "median.png"), beta=th["beta"],
                                         r_random=th["r_random"], n_boot=100, highlight="latent2"))
    _assert_figure(plots.training_curves(source, str(tmp_path / "mean.png"), statistic="mean", n_boot=100))
    perf = stats.final_performance(df[df["physics"] == "target"], n_boot=200)
    _assert_figure(plots.final_performance(perf, str(tmp_path / "final.png"), r_random=th["r_random"]))
    _assert_figure(plots.sweep_boxes(L.load_sweeps(full), str(tmp_path / "sweeps.png"), meta=L.load_sweeps_meta(full)))
    _assert_figure(plots.search_path([(2, 500.0), (1, math.inf)], str(tmp_path / "path.png"),
                                     t_native=th["t_native"], k_star=2))
    _assert_figure(plots.search_path([(2, 500.0)], str(tmp_path / "path_inf.png"), t_native=math.inf))
    _assert_figure(plots.explained_variance(os.path.join(full, "latent_spaces.npz"), str(tmp_path / "ev.png"),
                                            dims=[1, 2, 4]))


def test_figures_of_nothing_say_so_instead_of_failing(tmp_path):
    empty = L.load(str(tmp_path))
    _assert_figure(plots.training_curves(empty, str(tmp_path / "c.png")))
    _assert_figure(plots.final_performance(stats.final_performance(empty), str(tmp_path / "f.png")))
    _assert_figure(plots.search_path([], str(tmp_path / "s.png"), t_native=100.0))


def _figure_links(text):
    return re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)


def test_full_report(full, full_report):
    path = full_report
    assert path == os.path.join(full, "report.md")
    text = _read(path)
    assert "**Result: k~* = 2**" in text
    assert "## Missing" not in text
    th = L.load_threshold(full)
    assert f"| t_native (first eval step where the native median reaches beta) | {th['t_native']:,.0f} |" in text
    # the search table: dim 2 beats native at the t the log says, dim 1 never reaches beta
    assert re.search(r"\| 1 \| 2 \| 0\.\.2 \| 500 \| 500 \| 800 \| beats native \| left \|", text)
    assert re.search(r"\| 2 \| 1 \| 0\.\.1 \| never \| never \| 800 \| loses \| right \|", text)
    for agent in ("native", "latent2", "native+mu", "finetune-native", "finetune-latent2"):
        assert re.search(rf"^\| {re.escape(agent)} \| \d+ \| ", text, re.MULTILINE), agent
    assert "t_native / t" in text and "| damping | 1 (default) |" in text
    # Final performance: the median's order-statistic CI needs 5 seeds at 90% (this fake has 4),
    # the mean's Student-t CI beside it; in p_M, rliable's P(X > native) with its CI.
    assert "| agent | trials | median final step | median [CI] | its coverage | mean [90% CI] |" in text
    assert re.search(r"^\| native \| 4 \| [\d,]+ \| -?[\d.]+ \[n/a, n/a\] \| n/a \| -?[\d.]+ \[-?[\d.]+, -?[\d.]+\]",
                     text, re.MULTILINE)
    finals = stats.final_returns(L.load(full))
    target = finals[finals["physics"] == "target"]
    x, y = (target.loc[target["agent"] == a, "eval_return"].to_numpy(float) for a in ("latent2", "native"))
    p_hand = sum((a > b) + 0.5 * (a == b) for a in x for b in y) / (len(x) * len(y))
    assert re.search(rf"^\| latent2 \(k~\*\) \| 4 \| 4 \| {p_hand:.2f} \[", text, re.MULTILINE)
    # Belts say what they are: 4 seeds, so the median's is the seed range; the mean's a t band.
    assert "median eval return over seeds, belt: seed range (min-max)" in text
    assert "mean eval return over seeds, belt: 90% Student-t band" in text
    links = _figure_links(text)
    expected = {"explained_variance", "curves_source_median", "curves_source_mean", "curves_target_median",
                "curves_target_mean", "final_source", "final_target", "search_path", "sweeps"}
    assert {os.path.basename(link)[:-4] for link in links} == expected
    for link in links:
        assert not os.path.isabs(link)
        _assert_figure([os.path.join(full, link), os.path.join(full, link[:-4] + ".pdf")])


def test_report_is_reproducible(full, full_report):
    def body(text):
        return [line for line in text.splitlines() if "written 20" not in line]

    first = _read(full_report)
    assert body(_read(write_report(full, n_boot=200))) == body(first)


def test_empty_folder_gives_a_report_of_what_is_missing(tmp_path):
    text = _read(write_report(str(tmp_path)))
    assert "config: not written yet (config.yaml missing)" in text
    assert "search: not run yet (search.json missing)" in text
    assert "threshold: not run yet (threshold.json missing)" in text
    assert "No figures yet." in text
    assert os.listdir(tmp_path) == ["report.md"] or set(os.listdir(tmp_path)) <= {"report.md", "figures"}


def test_half_finished_experiment(tmp_path):
    """Native agents done, threshold set, the search half-way (log without 'done'), a torn result line,
    a trial with no evaluation yet: a partial report with what there is, no exception."""
    exp = make_experiment(str(tmp_path), stages=("native-source", "random-baseline", "latent-spaces", "threshold",
                                                 "search"), search_done=False, torn_line=True, empty_trial=True)
    text = _read(write_report(exp, n_boot=200))
    assert "search: in progress or stopped (search.json missing, search/search_log.jsonl present)" in text
    assert "target: not run yet (target.json missing)" in text and "sweeps: not run yet (sweeps.csv missing)" in text
    assert "Not finished: search.json missing (the search log below is the search so far)." in text
    assert re.search(r"\| 1 \| 2 \| 0\.\.2 \| 500 \|", text)  # the one decided step
    assert "| search | latent4 | 1 | 0 | 0 | 0 | n/a |" in text  # the trial without evaluations
    names = {os.path.basename(link) for link in _figure_links(text)}
    assert {"curves_source_median.png", "search_path.png", "final_source.png"} <= names
    assert "curves_target_median.png" not in names and "could not" not in text


def test_a_broken_artifact_is_reported_in_place(tmp_path):
    exp = make_experiment(str(tmp_path), stages=("native-source", "random-baseline", "threshold"))
    with open(os.path.join(exp, "threshold.json"), "w") as f:
        f.write('{"beta": ')  # truncated by hand (the pipeline writes atomically, people do not)
    text = _read(write_report(exp, n_boot=100))
    assert "could not" in text and "JSONDecodeError" in text


def test_salas_report_cli(full, tmp_path, capsys):
    assert main(["report", full]) == 0
    out = capsys.readouterr().out.strip()
    assert out == os.path.join(full, "report.md") and os.path.isfile(out)
    assert main(["report", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip()
    assert "does not exist" in err and len(err.splitlines()) == 1


@pytest.mark.slow
def test_report_on_the_smoke_experiment(smoke_experiment):
    """The real pipeline's folder: every section builds and every figure the data allows is drawn."""
    text = _read(write_report(smoke_experiment, n_boot=200))
    assert "could not" not in text and "## Missing" not in text
    names = {os.path.basename(link)[:-4] for link in _figure_links(text)}
    assert {"explained_variance", "curves_source_median", "curves_target_median", "final_source", "final_target",
            "search_path", "sweeps"} <= names
    for link in _figure_links(text):
        _assert_figure([os.path.join(smoke_experiment, link), os.path.join(smoke_experiment, link[:-4] + ".pdf")])


def test_the_report_shows_each_launch_and_says_when_their_cpus_differ(tmp_path):
    import copy
    import json

    from salas_ray import provenance

    exp = make_experiment(str(tmp_path))
    summary_path = os.path.join(exp, "summary.json")
    summary = json.load(open(summary_path)) if os.path.isfile(summary_path) else {"stages": {}}
    first = provenance.environment()
    other = copy.deepcopy(first)
    other["cpu"].update(model="Another CPU", torch_capability="AVX2", cpus=64)
    summary["runs"] = [{"started": "2026-12-01T10:00:00+0000", "stages": ["native-source"], "environment": first},
                       {"started": "2026-12-02T10:00:00+0000", "stages": ["search"], "environment": other}]
    summary["stages"] = {"native-source": {"done": True, "runs": [0]}, "search": {"done": True, "runs": [0, 1]}}
    with open(summary_path, "w") as f:
        json.dump(summary, f)
    text = _read(write_report(exp, n_boot=50))
    section = text.split("## Computed on", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| 0 ") or line.startswith("| 1 ")]
    assert len(rows) == 2 and "native-source, search" in rows[0] and rows[1].rstrip(" |").endswith("search")
    assert "Another CPU (AVX2, 64 CPUs)" in rows[1] and f"torch {first['packages']['torch']}" in rows[0]
    assert "The launches differ in cpu.model, cpu.torch_capability." in section


def test_the_stage_table_gives_each_stages_cpu_use_and_the_drivers_for_its_own_stages(tmp_path):
    import json

    exp = make_experiment(str(tmp_path))
    summary_path = os.path.join(exp, "summary.json")
    summary = json.load(open(summary_path)) if os.path.isfile(summary_path) else {"stages": {}}
    summary["stages"] = {
        "native-source": {"done": True, "wall_s_total": 1100.0, "cpu_utilisation": 0.874, "cpus": 2.0,
                          "startup_s": 9.0, "cpu_utilisation_after_startup": 0.881, "steal_share": 0.181},
        "latent-spaces": {"done": True, "wall_s_total": 2.5, "cpu_utilisation": None, "cpus": None,
                          "driver_cpu_utilisation": 0.96}}
    with open(summary_path, "w") as f:
        json.dump(summary, f)
    text = _read(write_report(exp, n_boot=50))
    row = lambda stage: next(line for line in text.splitlines() if line.startswith(f"| {stage} |"))  # noqa: E731
    assert "| 0.87 of 2 | 0.88 (after 9 s) | 18% |" in row("native-source")
    assert "| 0.96 CPUs (the driver alone) |" in row("latent-spaces")
