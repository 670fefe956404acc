"""`python -m benchmark ui [STUDY]`: the MLflow UI on the study record, on this machine only by default.

The MLflow server and everything it starts (uvicorn workers) run in a process group of their own, which
`ui` stops when it stops: on Ctrl-C, on SIGTERM or SIGHUP, and, through a small guard process that
watches `ui`, even when `ui` itself is killed with SIGKILL. `ui` says when the server answers and prints
the address of the study's comparison (benchmark.record.saved_view: its agent cell runs, flat, with the columns
of a comparison, in MLflow's model-training view) and of the same runs' charts. With `--tracking-uri
http://HOST:PORT` (a running `mlflow server`) nothing is started: the view is written through that server and
its addresses on it are printed.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from benchmark import names
from benchmark.record import saved_view
from tasks.errors import InputError

HELP = "start the MLflow UI on the study record (127.0.0.1 unless --host and --allow-remote say otherwise)"
STOP_GRACE_SECONDS = 10.0
NO_AUTH_WARNING = (
    "warning: MLflow's UI has no authentication: anyone who can reach {host}:{port} can read, change and "
    "delete the record. Put authentication in front of it: keep --host 127.0.0.1 and reach it through an SSH "
    "tunnel (ssh -L {port}:127.0.0.1:{port} THIS_HOST), or a reverse proxy with authentication (nginx or "
    "Caddy with basic auth and TLS) on 127.0.0.1, or run `mlflow server --app-name basic-auth` yourself.")

# Runs in a process of its own: when `ui` dies by any means its end of the pipe closes, and the guard
# stops the server's process group (TERM, then KILL after the grace period).
_GUARD = """
import os, signal, sys, time
group, grace = int(sys.argv[1]), float(sys.argv[2])
sys.stdin.buffer.read()
for sig in (signal.SIGTERM, signal.SIGKILL):
    try:
        os.killpg(group, sig)
    except ProcessLookupError:
        break
    deadline = time.monotonic() + grace
    while time.monotonic() < deadline:
        try:
            os.killpg(group, 0)
        except ProcessLookupError:
            sys.exit(0)
        time.sleep(0.1)
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", nargs="?", default=None,
                        help="open on this study's runs (default: the study with the most recent run)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="interface to listen on (default 127.0.0.1: this machine only; any other needs "
                             "--allow-remote)")
    parser.add_argument("--allow-remote", action="store_true",
                        help="confirm listening on a non-loopback --host although MLflow's UI has no authentication")
    parser.add_argument("--port", type=int, default=5000, help="port (default 5000)")
    parser.add_argument("--tracking-uri", default=None,
                        help="the store to show (default: $MLFLOW_TRACKING_URI, else sqlite under --results-dir)")
    parser.add_argument("--results-dir", type=Path, default=Path("results"), help="default: results")
    parser.add_argument("--ready-timeout", type=float, default=600.0,
                        help="seconds to wait for the server to answer (default 600)")


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_host(host: str, allow_remote: bool) -> None:
    """A non-loopback interface only with --allow-remote, and then with the warning."""
    if is_loopback(host):
        return
    if not allow_remote:
        raise InputError(f"--host {host}: not a loopback address; MLflow's UI has no authentication, so listening "
                         f"on {host} needs --allow-remote (allowed without it: 127.0.0.1, ::1, localhost)")


def command(args: argparse.Namespace) -> list[str]:
    """The `mlflow server` command line for these arguments."""
    from benchmark.record.tracking import resolve_tracking_uri, sqlite_path, store_exists

    uri = resolve_tracking_uri(args.tracking_uri, args.results_dir)
    if not store_exists(uri):
        raise InputError(f"--tracking-uri: no store at {uri}; run a study first (python -m benchmark run quick)")
    cmd = [sys.executable, "-m", "mlflow", "server", "--backend-store-uri", uri, "--host", args.host,
           "--port", str(args.port), "--workers", "1"]
    db = sqlite_path(uri)
    if db is not None:  # runs' artifacts live beside the database (see benchmark.record.tracking)
        cmd += ["--default-artifact-root", (db.parent / "mlartifacts").as_uri()]
    return cmd


def find_study(uri: str, study: str | None) -> tuple[str, str | None]:
    """(study name, its experiment id): the named study, else the one with the most recent invocation
    ("", None in a store without any)."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=uri)
    if study is None:
        ids = [e.experiment_id for e in client.search_experiments()]
        latest = client.search_runs(ids, f"tags.`{names.RUN_KIND}` = '{names.RUN_KIND_PARENT}'", max_results=1,
                                    order_by=["attributes.start_time DESC"]) if ids else []
        if not latest:
            return "", None
        experiment = client.get_experiment(latest[0].info.experiment_id)
    else:
        experiment = client.get_experiment_by_name(study)
        if experiment is None:
            known = sorted(e.name for e in client.search_experiments())
            raise InputError(f"study {study!r}: not in the store {uri} (it holds: {', '.join(known) or 'nothing'})")
    return experiment.name, experiment.experiment_id


def prepare_view(uri: str, study: str) -> None:
    """Give the study's experiment its saved view and its cell runs their order tags, where a record
    written before them lacks them (benchmark.record.saved_view)."""
    from benchmark.record.tracking import StudyRecord

    record = StudyRecord(uri, study, create=False)
    saved_view.publish(record.client, record.experiment_id)
    saved_view.add_order_tags(record.client, record.cell_runs(), saved_view.method_order(record.study_file()))


def wait_ready(url: str, server: subprocess.Popen, timeout: float) -> bool:
    """True once the server answers its health check; False if it exited or did not answer in time."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and server.poll() is None:
        try:
            with urllib.request.urlopen(f"{url}/health", timeout=2) as response:
                if response.status == 200:
                    return True
        except OSError:
            pass
        time.sleep(0.5)
    return False


def stop_group(server: subprocess.Popen, grace: float = STOP_GRACE_SECONDS) -> None:
    """Stop the server's whole process group: TERM, then KILL what is left after `grace` seconds."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(server.pid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline:
            server.poll()
            try:
                os.killpg(server.pid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.1)


def is_server(uri: str) -> bool:
    """A tracking URI of a running MLflow server (http or https): it has its UI already."""
    return uri.split("://", 1)[0].lower() in ("http", "https")


def show_on_server(uri: str, study_name: str | None) -> int:
    """`ui --tracking-uri http://HOST:PORT`: the server is running and serves its own UI, so nothing is
    started; the study's view is written through it and its addresses printed."""
    study, experiment_id = find_study(uri, study_name)
    base = uri.rstrip("/")
    if experiment_id is None:
        print(f"the tracking server {base} holds no study yet: {base}/#/experiments", flush=True)
        return 0
    prepare_view(uri, study)
    print(f"on the running tracking server (nothing started): {base}/{saved_view.page(experiment_id)} "
          f"(study {study}'s agents, compared)", flush=True)
    print(f"charts (score against data size, training loss): {base}/{saved_view.page(experiment_id, charts=True)}",
          flush=True)
    return 0


def run(args: argparse.Namespace) -> int:
    if not 0 < args.port < 65536:
        raise InputError(f"--port: got {args.port}; allowed: 1..65535")
    from benchmark.record.tracking import resolve_tracking_uri

    uri = resolve_tracking_uri(args.tracking_uri, args.results_dir)
    if is_server(uri):
        return show_on_server(uri, args.study)
    check_host(args.host, args.allow_remote)
    cmd = command(args)
    uri = cmd[cmd.index("--backend-store-uri") + 1]
    study, experiment_id = find_study(uri, args.study)
    if not is_loopback(args.host):
        print(NO_AUTH_WARNING.format(host=args.host, port=args.port), file=sys.stderr, flush=True)
    host = f"[{args.host}]" if ":" in args.host else args.host
    url = f"http://{'127.0.0.1' if args.host in ('0.0.0.0', '::') else host}:{args.port}"
    print(f"starting the MLflow UI on {host}:{args.port} (store {uri}); Ctrl-C stops it", flush=True)
    # No GenAI job runner (huey consumers): the record needs none, and they slow the start.
    env = {**os.environ, "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}
    server = subprocess.Popen(cmd, env=env, start_new_session=True)
    guard = subprocess.Popen([sys.executable, "-c", _GUARD, str(server.pid), str(STOP_GRACE_SECONDS)],
                             stdin=subprocess.PIPE, start_new_session=True)

    def stop(signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    previous = {s: signal.signal(s, stop) for s in (signal.SIGTERM, signal.SIGHUP)}
    started = time.monotonic()
    try:
        if experiment_id is not None:
            prepare_view(uri, study)  # while the server starts
        if not wait_ready(url, server, args.ready_timeout):
            why = f"exited with code {server.returncode}" if server.poll() is not None else \
                f"did not answer within {args.ready_timeout:.0f} s"
            print(f"error: the MLflow server {why}", file=sys.stderr)
            return 1
        if experiment_id is None:
            print(f"ready after {time.monotonic() - started:.0f} s: {url}/#/experiments", flush=True)
        else:
            print(f"ready after {time.monotonic() - started:.0f} s: {url}/{saved_view.page(experiment_id)} "
                  f"(study {study}'s agents, compared)", flush=True)
            print(f"charts (score against data size, training loss): {url}/"
                  f"{saved_view.page(experiment_id, charts=True)}", flush=True)
        return 0 if server.wait() == 0 else 1
    except KeyboardInterrupt:
        return 0
    finally:
        stop_group(server)
        guard.stdin.close()  # the group is gone: the guard finds nothing left to stop
        guard.wait()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
