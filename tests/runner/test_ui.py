"""`python -m benchmark ui`: a real MLflow server, ready when it says so, on the study's runs, and gone
with everything it started when `ui` is stopped or killed."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from argparse import Namespace
from pathlib import Path

import pytest

from benchmark import names
from benchmark.cli import main, ui
from benchmark.study import load_study
from benchmark.tracking import StudyRecord, default_tracking_uri
from tasks.errors import InputError

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False


def test_a_non_loopback_host_needs_confirmation_and_warns(tmp_path, capsys):
    (tmp_path / "mlflow.db").touch()
    assert main(["ui", "--host", "0.0.0.0", "--results-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--allow-remote" in err and "no authentication" in err
    for host in ("127.0.0.1", "::1", "localhost", "127.0.0.5"):
        ui.check_host(host, allow_remote=False)
    with pytest.raises(InputError):
        ui.check_host("192.168.1.4", allow_remote=False)
    ui.check_host("192.168.1.4", allow_remote=True)
    warning = ui.NO_AUTH_WARNING.format(host="0.0.0.0", port=5000)
    assert "no authentication" in warning and "ssh -L 5000:127.0.0.1:5000" in warning and "basic-auth" in warning


def test_ui_command_line(tmp_path):
    args = Namespace(host="127.0.0.1", port=5000, tracking_uri=None, results_dir=tmp_path)
    Path(tmp_path / "mlflow.db").touch()
    cmd = ui.command(args)
    assert cmd[cmd.index("--workers") + 1] == "1" and "server" in cmd


@pytest.mark.parametrize("how", [signal.SIGKILL, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)],
                         ids=["SIGKILL", "SIGTERM"])
def test_ui_is_ready_on_the_study_and_leaves_nothing_behind(tmp_path, how):
    record = StudyRecord(default_tracking_uri(tmp_path), "smoke")
    record.start_invocation(load_study("smoke"), 1, 0)
    record.end_invocation(0, 0, 0.0)
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "benchmark", "ui", "smoke", "--port", str(port),
                             "--results-dir", str(tmp_path)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("ready after"):
                break
        assert lines and lines[-1].startswith("ready after"), lines
        url = lines[-1].split(": ", 1)[1].split(" ")[0]
        assert f"#/experiments/{record.experiment_id}/runs?searchFilter=" in url and "cell" in url
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=10) as response:
            assert response.status == 200  # ready means answering
        experiment = record.client.get_experiment(record.experiment_id)
        assert experiment.tags[names.T_EXPERIMENT_KIND] == names.EXPERIMENT_KIND  # the classic runs view
        server_pgid = next(int(p) for p in _children_pgids(proc.pid))
        os.kill(proc.pid, how)  # killed by PID, as a user does
        proc.wait(timeout=60)
        deadline = time.monotonic() + 60
        while (group_alive(server_pgid) or listening(port)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not group_alive(server_pgid) and not listening(port)
    finally:
        if proc.poll() is None:
            proc.kill()


def _children_pgids(pid: int) -> list[str]:
    """Process groups of `pid`'s children (the server's group, the guard's)."""
    out = subprocess.run(["ps", "-o", "pgid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [p for p in out.split() if p != str(os.getpgid(pid))]
