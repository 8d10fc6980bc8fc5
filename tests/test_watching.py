"""Watching a run as a user does, with the real parts: the Ray dashboard's API and pages (a headless
Chromium driven by Playwright), a real Prometheus scraping the run's metrics endpoint, and the
shipped Grafana dashboard's queries against it. One smoke experiment serves every test here: its
target stage is given a budget long enough to still be running while they look.

A missing part (Debian's prometheus or chromium, the playwright or grafana-foundation-sdk
package) skips its test with the reason; .ci/run installs them all. Set SALAS_SCREENSHOTS=DIR
to keep the browser's screenshots (docs/images/ holds the published ones).
"""

import dataclasses
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import urllib.parse
import urllib.request

import pytest

from tests.helpers import ROOT, smoke_args, wait_for

pytestmark = pytest.mark.slow  # a real Ray driver, and real servers beside it

SALAS = [sys.executable, "-c", "import sys; from salas_ray.cli import main; sys.exit(main())"]
PROMETHEUS = shutil.which("prometheus")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def token() -> str:
    path = os.path.expanduser("~/.ray/auth_token")
    return open(path).read().strip() if os.path.isfile(path) else ""


def get(url: str, timeout: float = 10.0) -> str:
    """GET with Ray's auth token when token authentication is on (Ray 2.60's default)."""
    headers = {"Authorization": f"Bearer {token()}"} if token() else {}
    with urllib.request.urlopen(urllib.request.Request(url, headers=headers), timeout=timeout) as response:
        return response.read().decode()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclasses.dataclass
class Run:
    proc: subprocess.Popen
    dashboard: str
    metrics: str
    exp: str


@pytest.fixture(scope="module")
def run(tmp_path_factory, smoke_experiment):
    """`salas run smoke` in a subprocess, from its start to a kill once every test has looked;
    the fixture returns when the search is done and the target stage is training. Its natives,
    baseline, dataset and latent spaces are the shared experiment's (--from): what is watched
    runs from the threshold on."""
    storage = tmp_path_factory.mktemp("watched")
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["RAY_metrics_report_interval_ms"] = "1000"  # gauges reach the endpoint within a second
    log_path = storage / "driver.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen(SALAS + smoke_args(storage, "budgets.target=20000", "--from", smoke_experiment),
                                cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        def urls():
            text = log_path.read_text()
            dashboard = re.search(r"Ray dashboard: (\S+)", text)
            metrics = re.search(r"Prometheus metrics \([^)]*\): (\S+)", text)
            return (dashboard.group(1), metrics.group(1)) if dashboard and metrics else None

        dashboard, metrics = wait_for(urls, 180, "the dashboard and metrics URLs", proc)
        exp = os.path.join(str(storage), "smoke")
        wait_for(lambda: os.path.isfile(os.path.join(exp, "search.json")) and os.path.isdir(
            os.path.join(exp, "target_native")), 600, "the search to end and the target stage to start", proc)
        yield Run(proc, dashboard, metrics, exp)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver (and nothing it could clean up)
        proc.wait(timeout=60)


def test_the_dashboard_names_the_job_and_each_trials_actor(run):
    """The Jobs page's Name column is the job's metadata job_name; the Actors page's Repr column
    is each trial actor's __repr__ (the dashboard's own API, as its pages read it)."""
    assert json.loads(get(f"{run.dashboard}/api/version"))["ray_version"].startswith("2.60")
    text = get(run.metrics)  # the node's endpoint, which Prometheus scrapes
    assert re.search(r"ray_salas_search_lo_dim\S* ", text) and "ray_salas_trial_env_steps{" in text
    jobs = json.loads(get(f"{run.dashboard}/api/jobs/"))
    job = next(j for j in jobs if (j.get("metadata") or {}).get("job_name") == "salas run smoke")
    assert job["metadata"]["salas_experiment_dir"] == run.exp and job["metadata"]["salas_experiment"] == "smoke"

    def reprs():
        return {a.get("reprName") for a in json.loads(get(f"{run.dashboard}/logical/actors"))["data"]["actors"].values()}

    # A trial's Repr is set once its actor has built its algorithm: the target's may take a moment.
    names = wait_for(lambda: (lambda r: r if any(re.fullmatch(r"target_native native seed10\d\d", n or "") for n in r)
                              else None)(reprs()), 120, "the target trials' actors", run.proc)
    # (the natives are the shared run's, taken with --from: no actor of this run trained them)
    assert {"search latent2 seed0", "search latent2 seed1"} <= names, names
    assert not any((n or "").startswith("native_source") for n in names), names


# ---- Prometheus ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def prometheus(run, tmp_path_factory):
    """A real Prometheus on a loopback port scraping the run's metrics endpoint every second."""
    if PROMETHEUS is None:
        pytest.skip("no prometheus binary (Debian's prometheus package; .ci/run installs it)")
    folder = tmp_path_factory.mktemp("prometheus")
    target = urllib.parse.urlparse(run.metrics).netloc
    (folder / "prometheus.yml").write_text(
        "global: {scrape_interval: 1s, evaluation_interval: 1s}\n"
        f"scrape_configs: [{{job_name: ray, static_configs: [{{targets: ['{target}']}}]}}]\n")
    port = free_port()
    proc = subprocess.Popen([PROMETHEUS, f"--config.file={folder / 'prometheus.yml'}",
                             f"--storage.tsdb.path={folder / 'data'}", f"--web.listen-address=127.0.0.1:{port}"],
                            stdout=open(folder / "prometheus.log", "w"), stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_for(lambda: _ready(url), 60, "Prometheus to start", proc)
        yield url
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def _ready(url: str) -> bool:
    try:
        return "Ready" in urllib.request.urlopen(f"{url}/-/ready", timeout=2).read().decode()
    except OSError:
        return False


def promql(url: str, expr: str):
    """The instant vector of `expr` (a ValueError when Prometheus refuses the expression)."""
    body = json.loads(urllib.request.urlopen(f"{url}/api/v1/query?query={urllib.parse.quote(expr)}",
                                             timeout=10).read().decode())
    if body.get("status") != "success":
        raise ValueError(f"{expr}: {body}")
    return body["data"]["result"]


def test_prometheus_scrapes_every_trial_and_the_search_as_salas_status_sees_them(run, prometheus):
    from salas_ray.pipeline import load_config
    from salas_ray.pipeline.progress import progress
    from salas_ray.tune_io.trial_folders import read_trials

    search_trials = read_trials(os.path.join(run.exp, "search"))
    series = wait_for(lambda: (lambda r: r if len(r) == len(search_trials) else None)(
        promql(prometheus, 'ray_salas_trial_env_steps{stage="search"}')), 60, "every search trial's series")
    on_disk = {(layout_agent(r.params), str(r.seed)): int(r.steps[-1]) for r in search_trials}
    scraped = {(s["metric"]["agent"], s["metric"]["seed"]): int(float(s["value"][1])) for s in series}
    assert scraped == on_disk  # finished trials: their last result, exactly
    assert all(s["metric"]["experiment"] == "smoke" and s["metric"]["dim"] for s in series)
    # The search is done: Prometheus and `salas status` agree on it, and on the stages' steps.
    exp = load_config(os.path.join(run.exp, "config.yaml"))
    status = progress(run.exp, exp)
    assert status.search["result"] is not None
    assert [float(s["value"][1]) for s in promql(prometheus, "ray_salas_search_current_dim")] == [-1.0]
    for stage in ("native-source", "search"):
        row = next(r for r in status.stages if r.stage == stage)
        got = promql(prometheus, f'ray_salas_stage_env_steps{{stage="{stage}"}}')
        assert [float(s["value"][1]) for s in got] == [float(row.done_steps)], stage
        state = promql(prometheus, f'ray_salas_stage_state{{stage="{stage}"}}')
        assert [float(s["value"][1]) for s in state] == [2.0]  # done


def layout_agent(params):
    from salas_ray import layout

    return layout.agent_of(params)


def test_the_grafana_dashboards_queries_parse_and_return_data_from_the_run(run, prometheus):
    """Every PromQL expression of the shipped dashboard (its variables filled in) parses and
    returns data from the run; each variable's label is on its metric. (That the JSON is
    Grafana's dashboard model: tests/test_dashboard.py.)"""
    from salas_ray.pipeline.dashboard import GRAFANA_DASHBOARD

    shipped = json.load(open(GRAFANA_DASHBOARD))
    exprs = [t["expr"] for panel in shipped["panels"] for t in panel["targets"]]
    assert len(exprs) >= 8
    for expr in exprs:
        concrete = expr.replace("$experiment", "smoke").replace("$SessionName", ".*")
        result = wait_for(lambda: promql(prometheus, concrete), 90, f"data for {concrete}")
        assert result, concrete
    for variable in shipped["templating"]["list"][1:]:  # label_values(metric, label): the label is there
        metric, label = re.fullmatch(r"label_values\((\w+), (\w+)\)", variable["query"]).groups()
        series = promql(prometheus, metric)
        assert series and all(label in s["metric"] for s in series), (metric, label)


# ---- the dashboard in a browser --------------------------------------------------------------

def test_a_browser_shows_the_runs_name_on_the_jobs_page_and_trial_names_on_the_actors_page(run, tmp_path):
    if CHROMIUM is None:
        pytest.skip("no chromium (Debian's chromium package; .ci/run installs it)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    keep = os.environ.get("SALAS_SCREENSHOTS")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=[
            "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
            "--disable-component-update", "--disable-sync"])
        try:
            page = browser.new_page(viewport={"width": 1600, "height": 1000},
                                    extra_http_headers={"Authorization": f"Bearer {token()}"} if token() else {})
            for route, wanted, shot in (("#/jobs", "salas run smoke", "dashboard_jobs.png"),
                                        ("#/actors", "search latent", "dashboard_actors.png")):
                page.goto(f"{run.dashboard}/{route}")
                page.get_by_text(re.compile(re.escape(wanted))).first.wait_for(timeout=60_000)
                path = tmp_path / shot
                page.screenshot(path=str(path), full_page=False)
                assert path.stat().st_size > 10_000
                if keep:
                    os.makedirs(keep, exist_ok=True)
                    shutil.copyfile(path, os.path.join(keep, shot))
        finally:
            browser.close()
