"""Who gets in (issue 28, section 5; docs/cluster.md, "Who gets in"): what the local Ray that
`salas run` starts listens on, and what it lets in without Ray's token.

Measured on Ray 2.60, the facts this pins down (a Ray upgrade that changes one fails here, and
the doc must change with it):
- the dashboard listens on the loopback interface only, and refuses a request without the token;
- the control plane (GCS, raylets, workers: gRPC) listens on every interface, even when asked for
  127.0.0.1 (ray.init turns a loopback node IP into the machine's address), and refuses a client
  without the token;
- the Prometheus metrics endpoint listens on every interface and needs no token: it is read-only
  numbers, and holds no token.
"""

import json
import os
import subprocess
import sys
import textwrap
import urllib.error
import urllib.request

import pytest

from tests.helpers import ROOT

pytestmark = pytest.mark.slow  # a local Ray instance in a subprocess

START = textwrap.dedent("""
    import json, os, sys, time
    import psutil, ray
    from salas_ray.pipeline.runner import connect_ray

    watch = connect_ray(None)  # what `salas run` does without --address
    me = psutil.Process(os.getpid())
    pids = {p.pid for p in me.children(recursive=True)} | {me.pid}
    listening = sorted({(c.laddr.ip, c.laddr.port, psutil.Process(c.pid).name())
                        for c in psutil.net_connections("tcp") if c.status == "LISTEN" and c.pid in pids})
    print(json.dumps({"watch": watch, "gcs": ray.get_runtime_context().gcs_address, "listening": listening}),
          flush=True)
    sys.stdin.read()  # hold Ray until the test is done
    ray.shutdown()
""")

PROBE = textwrap.dedent("""
    import sys, ray
    try:
        ray.init(address=sys.argv[1], log_to_driver=False, logging_level="ERROR")
        print("CONNECTED")
    except ConnectionError as err:
        print("REFUSED", err)
""")


def _status(url):
    try:
        with urllib.request.urlopen(url, timeout=10) as response:
            return response.status, response.read().decode()
    except urllib.error.HTTPError as err:
        return err.code, ""


def test_the_local_ray_of_salas_run_lets_nothing_in_without_its_token(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    ray_proc = subprocess.Popen([sys.executable, "-c", START], cwd=ROOT, env=env, stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, text=True)
    try:
        info = json.loads(ray_proc.stdout.readline())
        by_port = {}
        for ip, port, name in info["listening"]:
            by_port.setdefault(port, set()).add(ip)
        dashboard_port = int(info["watch"]["dashboard"].rsplit(":", 1)[1].rstrip("/"))
        assert by_port[dashboard_port] <= {"127.0.0.1", "::1"}, by_port[dashboard_port]
        status, _ = _status(info["watch"]["dashboard"] + "/api/jobs/")
        assert status == 401  # no token, no jobs list
        gcs_port = int(info["gcs"].rsplit(":", 1)[1])
        assert by_port[gcs_port] & {"0.0.0.0", "::"}  # every interface: so the token must hold
        no_token = {k: v for k, v in env.items() if not k.startswith("RAY_")}
        no_token["HOME"] = str(tmp_path)  # no ~/.ray/auth_token
        # One connect attempt, not Ray's twenty a second apart: a refusal for the token is final.
        no_token["RAY_gcs_server_port_wait_time_s"] = "1"
        probe = subprocess.run([sys.executable, "-c", PROBE, info["gcs"]], cwd=str(tmp_path), env=no_token,
                               capture_output=True, text=True, timeout=120)
        assert probe.stdout.startswith("REFUSED"), probe.stdout + probe.stderr[-2000:]
        assert "InvalidAuthToken" in probe.stderr or "token" in probe.stdout.lower()
        metrics_port = int(info["watch"]["metrics"].rsplit(":", 1)[1].split("/")[0])
        assert by_port[metrics_port] & {"0.0.0.0", "::"}
        status, text = _status(info["watch"]["metrics"])
        assert status == 200 and "ray_" in text  # open to read, as docs/cluster.md says ...
        token_file = os.path.expanduser("~/.ray/auth_token")
        if os.path.isfile(token_file):
            assert open(token_file).read().strip() not in text  # ... and no token in it
    finally:
        ray_proc.stdin.close()
        ray_proc.wait(timeout=60)
