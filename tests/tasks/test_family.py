"""The task-family seam: specs state their family, score kind, time limit and evaluation plan; gymnasium
makes a task's env from its entry point in a fresh process; generic code never imports a family."""

import ast
import subprocess
import sys
from pathlib import Path

from tasks.family import SCORE_KINDS, TaskSpec
from tasks.registry import FAMILIES, get_task, task_names

ROOT = Path(__file__).resolve().parents[2]


def test_every_task_states_its_family_score_and_plan():
    for name in task_names():
        spec = get_task(name)
        assert isinstance(spec, TaskSpec)
        assert spec.family in FAMILIES and spec.score_kind in SCORE_KINDS
        plan = spec.eval_plan(7)
        assert len({(t.ic, t.trial) for t in plan}) == len(plan) >= 1  # chopsticks 48, gym 10
        assert plan == spec.eval_plan(7) and plan != spec.eval_plan(8)


def test_gymnasium_makes_the_env_without_importing_tasks_first():
    code = (
        "import sys, gymnasium\n"
        "from gymnasium.envs.registration import EnvSpec\n"
        # a spec alone (as a vector env's worker receives it): the entry point string imports its module
        "spec = EnvSpec('x/GraspCube-v3', entry_point='tasks.chopsticks.env:ChopstickEnv',"
        " kwargs={'task': 'GraspCube'}, max_episode_steps=100)\n"
        "assert 'tasks' not in sys.modules\n"
        "obs, info = gymnasium.make(spec).reset(seed=0)\n"
        "env = gymnasium.make('tasks.registry:ccil_bench/GraspCube-v3')\n"
        "assert env.spec.max_episode_steps == 100, env.spec\n"
        "assert env.spec.entry_point == spec.entry_point, env.spec\n"
        "print(obs.shape, info['success'])\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(15,) False"


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


# Generic code: it sees tasks only through TaskSpec and methods only through their declaration.
GENERIC = [ROOT / "tasks" / f for f in ("rollout.py", "registry.py", "family.py", "datasets.py", "plugins.py")]
GENERIC += [ROOT / "benchmark" / f for f in ("study/protocol.py", "study/design.py", "study/cell.py",
                                             "planning/plan.py", "planning/jobs.py", "planning/work.py",
                                             "running/invocation.py", "running/journal.py",
                                             "study/estimate.py", "record/tracking.py", "names.py",
                                             "execution/executor.py", "execution/scheduler.py",
                                             "record/transfer.py", "study/policy_factory.py")]


# The study's default reference method (the method every other is paired with and compared to).
ALLOWED = {("benchmark/study/design.py", "bc")}


def method_words() -> dict[str, str]:
    """Every string that names a registered method's own things -> whose: its name, its stages, its metrics,
    and its parameters that not every method has (shared ones such as train_steps are everyone's)."""
    from dataclasses import fields

    from baselines.registry import METHODS

    params = {name: {f.name for f in fields(m.config_cls)} for name, m in METHODS.items()}
    shared = set.intersection(*params.values())
    words = {}
    for name, method in METHODS.items():
        for word in (name, *(s.name for s in method.stages), *method.metrics, *(params[name] - shared)):
            words[word] = name
    return words


def test_the_guard_knows_every_method_s_words():
    words = method_words()
    for word in ("bc", "noise_bc", "ccil", "dynamics", "lipschitz", "quantile", "noise_std", "num_labels"):
        assert word in words, word
    assert "train_steps" not in words  # every method's


def test_generic_code_imports_no_family_and_names_no_method():
    words = method_words()
    for path in GENERIC:
        imported = _imports(path)
        assert not [m for m in imported if m.startswith("tasks.chopsticks")], path
        assert not [m for m in imported if m.startswith("baselines.") and m.split(".")[1] in words], path
        source = path.read_text()
        assert "dynamics_key" not in source, path
        constants = {n.value for n in ast.walk(ast.parse(source)) if isinstance(n, ast.Constant)}
        where = path.relative_to(ROOT).as_posix()
        named = sorted(f"{c!r} ({words[c]})" for c in constants
                       if isinstance(c, str) and c in words and (where, c) not in ALLOWED)
        assert not named, f"{where} names a method's own things: {', '.join(named)}"
