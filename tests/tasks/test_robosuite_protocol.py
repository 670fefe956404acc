"""The protocol on robosuite tasks: batches of trials, evaluation over processes (same rows whatever the
number), the experts' calibration, rollout videos from robosuite's offscreen renderer."""

from __future__ import annotations

import imageio.v2 as imageio
import numpy as np
import pytest

from benchmark.study.protocol import batches, eval_processes, evaluate, record_rollout
from tasks.errors import InputError
from tasks.registry import get_task


def test_batches_and_processes(monkeypatch):
    lift, cube = get_task("Lift"), get_task("GraspCube")
    work = batches(lift, lift.eval_plan(0))
    assert [len(b) for b in work] == [4] * 12 and sum(work, []) == list(range(48))
    assert batches(cube, cube.eval_plan(0)) == [list(range(48))]  # the chopsticks: one batch, as before
    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # a cell granted one core (LocalPool, Ray)
    assert eval_processes(lift) == 1
    monkeypatch.setenv("OMP_NUM_THREADS", "8")
    assert eval_processes(lift) == lift.eval_processes == 2
    assert eval_processes(cube) == 1 and eval_processes(cube, 2) == 1  # never more processes than batches
    with pytest.raises(InputError, match="processes 0"):
        eval_processes(lift, 0)


def test_rollout_video_from_robosuites_renderer(tmp_path):
    spec = get_task("Lift")
    path = record_rollout(spec.make_expert(), "Lift", 0, [(3, 1)], tmp_path / "lift.mp4", width=96, height=80)
    frames = imageio.mimread(path)
    assert len(frames) > 20 and frames[0].shape == (80, 96, 3)
    assert np.std(frames[0]) > 10  # a scene, not a blank buffer
    assert not np.array_equal(frames[0], frames[-1])  # the arm moved


@pytest.mark.slow
@pytest.mark.parametrize("task", ["Lift", "NutAssemblySquare"])
def test_expert_calibration_and_process_count(task):
    """The expert's success over the 48 trials is >= 80%, and 1 or 2 processes give the same rows."""
    expert = get_task(task).make_expert()
    one = evaluate(expert, task, 0, processes=1)
    two = evaluate(expert, task, 0, processes=2)
    assert one.trials == two.trials
    assert one.n_success >= 39, one.n_success
