"""`run --executor ray --address` where no head node answers: one line within a bounded time, exit 2,
nothing left running, nothing written. A real `benchmark run` process against a closed loopback port."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tests.runner.conftest import MICRO, write_study

ROOT = Path(__file__).resolve().parents[2]
BOUND_SECONDS = 30


def closed_port() -> int:
    """A loopback port nothing listens on (bound once by the OS's choice, then closed)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def session_processes(sid: int) -> list[int]:
    """Processes of session `sid` still alive (the command's children included)."""
    alive = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if os.getsid(int(entry.name)) == sid:
                    alive.append(int(entry.name))
            except OSError:
                pass
    return alive


def test_an_address_nobody_answers_is_one_line_and_exit_2(tmp_path):
    pytest.importorskip("ray")
    study = write_study(tmp_path, MICRO, "micro.toml")
    address = f"127.0.0.1:{closed_port()}"
    results = tmp_path / "results"
    proc = subprocess.Popen([sys.executable, "-m", "benchmark", "run", str(study), "--executor", "ray", "--address",
                             address, "--results-dir", str(results)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=BOUND_SECONDS)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f"`run --address {address}` still running after {BOUND_SECONDS} s")
    assert proc.returncode == 2, out + err
    assert err.startswith(f"error: --address {address}: no Ray head node answers there") and \
        len(err.strip().splitlines()) == 1, err
    assert session_processes(proc.pid) == []  # no Ray process (raylet, GCS, worker) outlives the command
    assert not (results / "mlflow.db").exists()
