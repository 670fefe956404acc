"""The dependency scheduler: shared work just before its first user, a job built from its dependencies' results, a failure or
a refusal passed down to what depends on it, nothing else stopped."""

from __future__ import annotations

from benchmark.execution.executor import SerialExecutor
from benchmark.execution.scheduler import Node, schedule


def work(job: tuple[str, int]) -> tuple[str, int]:
    name, value = job
    if value < 0:
        raise ValueError(f"{name} failed")
    return name, value


def run(nodes, admit=lambda node: ""):
    done, failed, refused, order = {}, {}, {}, []

    def on_done(node, result):
        order.append(node.key)
        if isinstance(result, BaseException):
            failed[node.key] = str(result)
            return str(result)
        done[node.key] = result[1]
        return ""

    schedule(SerialExecutor(), work, nodes, on_done=on_done, on_failed=lambda n, e: failed.__setitem__(n.key, e),
             admit=admit, on_refused=lambda n, why: refused.__setitem__(n.key, why))
    return done, failed, refused, order


def test_dependencies_results_and_order():
    nodes = [
        Node("bc", lambda r: ("bc", r["data"][1] + 1), deps=("data",)),
        Node("ccil", lambda r: ("ccil", r["data"][1] + r["model"][1]), deps=("data", "model")),
        Node("model", lambda r: ("model", 10 * r["data"][1]), deps=("data",)),
        Node("data", lambda r: ("data", 2)),
    ]
    done, failed, refused, order = run(nodes)
    assert done == {"data": 2, "model": 20, "bc": 3, "ccil": 22} and not failed and not refused
    assert order == ["data", "bc", "model", "ccil"]  # the given order, each shared job just before its first user


def test_shared_work_is_not_front_loaded():
    """Two seeds, each a model and the cell that uses it: the first seed's cell finishes before the second
    seed's model starts, so an interrupted run leaves whole seeds finished, not two unused models."""
    nodes = [
        Node("cell0", lambda r: ("cell0", r["model0"][1]), deps=("model0",)),
        Node("cell1", lambda r: ("cell1", r["model1"][1]), deps=("model1",)),
        Node("model0", lambda r: ("model0", r["data"][1]), deps=("data",)),
        Node("model1", lambda r: ("model1", r["data"][1] + 1), deps=("data",)),
        Node("data", lambda r: ("data", 1)),
    ]
    done, _, _, order = run(nodes)
    assert done == {"data": 1, "model0": 1, "model1": 2, "cell0": 1, "cell1": 2}
    assert order == ["data", "model0", "cell0", "model1", "cell1"]


def test_a_failure_fails_its_dependents_only_and_a_refusal_skips_them():
    nodes = [
        Node("data", lambda r: ("data", 1)),
        Node("model", lambda r: ("model", -1), deps=("data",)),  # raises in the job
        Node("ccil", lambda r: ("ccil", 1), deps=("model",)),
        Node("ccil2", lambda r: ("ccil2", 1), deps=("ccil",)),
        Node("bc", lambda r: ("bc", 5), deps=("data",)),
        Node("other", lambda r: ("other", 7)),
        Node("after_other", lambda r: ("after_other", r["other"][1]), deps=("other",)),
    ]
    done, failed, refused, _ = run(nodes, admit=lambda n: "claimed elsewhere" if n.key == "other" else "")
    assert done == {"data": 1, "bc": 5}
    assert failed == {"model": "model failed", "ccil": "model failed", "ccil2": "model failed"}
    assert refused == {"other": "claimed elsewhere", "after_other": "claimed elsewhere"}


def test_simulated_wall_time_and_critical_path():
    from benchmark.execution.scheduler import simulate

    nodes = [Node("data", None), Node("model", None, deps=("data",)), Node("ccil", None, deps=("model",)),
             Node("bc1", None, deps=("data",)), Node("bc2", None, deps=("data",))]
    seconds = {"data": 10, "model": 30, "ccil": 20, "bc1": 25, "bc2": 25}
    assert simulate(nodes, seconds, 1) == (110, 60)  # everything in a row; the chain data-model-ccil
    # 2 workers: the model first (shared work), the BC cells beside it and after; no wave waits for all
    assert simulate(nodes, seconds, 2) == (60, 60)
    assert simulate(nodes, seconds, 8) == (60, 60)
