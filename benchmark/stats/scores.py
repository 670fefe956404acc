"""The score kinds: one object per way a task's trials are scored (`TaskSpec.score_kind` names it), supplying
everything that depends on it, so that nothing else branches on the kind.

A kind says how a trial row keeps its score and what a cell records of it (`trial_return`, `cell_metrics`, the
evaluation's JSON and LeRobot fields), how a cell's score is read back (`cell_score`), its estimate with its
interval, its per-agent, per-method and pooled comparisons over the array API of `benchmark.stats.statistics`,
and what the reports print of it: axis label and range, test names and letters, the protocol's sentence, and the
module of `reports` drawing its tables (`tables`, a module path: the stats sit below the reports).

The kinds are an entry-point group, `ccil_bench.score_kinds`, like every registry (`tasks.plugins`): the harness
declares `success` and `return` in its pyproject.toml; a plugin task family scored some third way declares its own
`ScoreKind` there and edits nothing here. Look one up with `get_score_kind(name)`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from benchmark import names
from benchmark.stats import statistics as st
from tasks.plugins import Registry, is_instance


class ScoreEstimate(NamedTuple):
    """A group of agents' score (one per training seed): the mean over seeds and its 95% interval."""

    n_success: int  # summed over seeds (for display only; never tested as one sample); 0 for a kind not counted
    n_trials: int
    rate: float  # the success rate, or the mean return
    low: float
    high: float
    seed_rates: tuple[float, ...]  # per seed


def stack(scores: Sequence[np.ndarray]) -> np.ndarray:
    """Agents' trial scores [initial conditions, trials] stacked as [seeds, initial conditions, trials]."""
    shapes = {s.shape for s in scores}
    if len(shapes) != 1:
        raise ValueError(f"agents of one group were evaluated on different protocols: {sorted(shapes)}")
    return np.stack(scores)


class ScoreKind:
    """The base of a score kind; the class attributes are what a kind declares, the methods what it computes.
    Trial scores come as arrays [initial conditions, trials] per agent, [seeds, initial conditions, trials] per
    group (a gym task: episodes x 1)."""

    name: str
    label: str  # the quantity on a figure's axis
    column: str  # the record's trial column holding the score (reports.record.TRIAL_COLUMNS)
    binary: bool  # 0/1 outcomes: a success count (sequential comparisons, the markdown tables, the success grids)
    ylim: tuple[float, float] | None  # a figure's y range (None: fitted to the data)
    tables: str  # the module of `reports` with agent_table, method_table, task_findings (record, task)
    agent_type: type  # what `compare_agents` gives
    agent_test: str  # the test deciding an agent's comparison
    agent_letter: str  # the per-seed counts' letter ('z/seed 2+ 0- of 5')
    protocol_note: str = ""  # the report's protocol page, once where a task is scored so ("": nothing)
    seed_means: bool = False  # a claim carries the per-seed means of its pair (the CCIL authors' statistic)
    differences_of_differences: bool = False  # a claim may be `against` another experiment
    curve_lead: str  # figure 1's caption where its first panels are of this kind ({shown}: the agents shown)
    curve_lines: str  # and what its lines and bands are ({seeds}: the training seeds)
    scale: float = 1.0  # a difference of scores in the claims' tables: times this (success: in points)
    difference_format: str = "{:+.0f}"
    bound_format: str = "{:+.0f}"  # an end of its interval

    # --- what the protocol records -----------------------------------------------------------------------
    def __repr__(self) -> str:
        return f"<score kind {self.name}>"

    def trial_return(self, ret: float | None) -> float | None:
        """What a trial row keeps of its episode's return (None: nothing)."""
        return None

    def evaluation_fields(self, returns: np.ndarray) -> dict[str, float]:
        """The kind's fields of `evaluate --json` beside the success counts."""
        return {}

    def summary(self, returns: np.ndarray) -> str:
        """The kind's line of `evaluate`'s printout beside the success counts ("": none)."""
        return ""

    def episode_fields(self, ret: float | None) -> dict[str, float]:
        """The kind's fields of one episode of the eval file (LeRobot's eval_info.json)."""
        return {}

    def aggregated_fields(self, returns: np.ndarray) -> dict[str, Any]:
        """The kind's fields of the eval file's aggregate beside the success counts."""
        return {}

    def cell_metrics(self, returns: np.ndarray, reference: tuple[float, float] | None) -> dict[str, float]:
        """The kind's metrics of an evaluated cell beside the success ones (names.SUCCESS_METRICS)."""
        return {}

    def cell_score(self, metrics: Mapping[str, float]) -> tuple[float, int]:
        """(score, trials) of a cell from its metrics (what a claim pools)."""
        raise NotImplementedError

    # --- estimates and comparisons ----------------------------------------------------------------------
    def estimate(self, scores: Sequence[np.ndarray]) -> ScoreEstimate:
        """The estimate of agents that differ only by training seed, each agent's trial scores in seed order."""
        raise NotImplementedError

    def interval_name(self, n_seeds: int) -> str:
        raise NotImplementedError

    def compare_agents(self, a: np.ndarray, b: np.ndarray) -> Any:
        """Agent a against its paired reference b (one training seed each)."""
        raise NotImplementedError

    def compare_methods(self, a: np.ndarray, b: np.ndarray) -> st.MethodComparison:
        """Method a against b over paired seeds: row s of both is seed s."""
        raise NotImplementedError

    def compare_pooled(self, a: np.ndarray, b: np.ndarray, n_trials: int) -> st.PooledComparison:
        """The pooled test of cell scores [replicates, levels] (`n_trials`: the fewest trials of a cell)."""
        raise NotImplementedError

    def pooled_floor(self, b: np.ndarray, n_trials: int) -> float:
        """The SD of the pooled differences standing in where the record shows no spread (0: none)."""
        return 0.0

    def agent_p(self, comparison: Any) -> float:
        """The p-value deciding an agent's comparison."""
        raise NotImplementedError

    def agent_signed(self, comparison: Any) -> tuple[float, float]:
        """(signed statistic or difference, p) of an agent's own test, for the per-seed counts."""
        raise NotImplementedError

    def agent_difference(self, comparison: Any) -> float:
        """The agent's score minus its reference's."""
        raise NotImplementedError

    def agent_label(self, comparison: Any, stars: Callable[[float], str], p: float) -> str:
        """The stars of an agent's comparison naming their tests (`stars`: with their direction)."""
        raise NotImplementedError

    def protocol(self, n_ics: int, n_trials: int) -> str:
        """The protocol page's words for a plan of this shape."""
        raise NotImplementedError

    def curve_caption(self, shown: str, seeds: Sequence[int], first: bool) -> str:
        """Figure 1's caption of this kind's panels (score against the number of demonstrations); `first`: they
        come first, else after another kind's."""
        lead = self.curve_lead.format(shown=shown) if first else f"Panels of tasks scored by {self.name}: "
        return lead + self.curve_lines.format(seeds=seeds)

    def difference_text(self, value: float) -> str:
        """A difference of two scores as the claims' tables print it."""
        return self.difference_format.format(self.scale * value)

    def bound_text(self, value: float) -> str:
        """An end of a difference's interval as the claims' tables print it."""
        return self.bound_format.format(self.scale * value)


class Success(ScoreKind):
    """Binary success (the env reports `info["success"]`): rates, the paper's z-test and Boschloo's per agent, the
    seed t-test with its binomial floor per method."""

    name = "success"
    label = "success rate"
    column = "success"
    binary = True
    ylim = (-0.02, 1.02)
    tables = "reports.pages"
    agent_type = st.AgentComparison
    agent_test = st.EXACT_TEST
    agent_letter = "z"
    curve_lead = "Success rate against the number of demonstrations, one panel per task. Agents: {shown}. "
    curve_lines = ("Lines: success rate (mean over training seeds {seeds} where several); bands: Wilson 95% interval "
                   "for one seed, percentile bootstrap over seeds and initial conditions for several (faint dots: "
                   "single seeds). ")
    scale = 100.0
    difference_format = "{:+.2f} pts"
    bound_format = "{:+.1f}"

    def cell_score(self, metrics: Mapping[str, float]) -> tuple[float, int]:
        n = int(metrics[names.M_N_TRIALS])
        return float(metrics[names.M_N_SUCCESS]) / n, n

    def estimate(self, scores: Sequence[np.ndarray]) -> ScoreEstimate:
        n_success = int(sum(o.sum() for o in scores))
        n_trials = int(sum(o.size for o in scores))
        if len(scores) == 1:
            low, high = st.wilson_interval(n_success, n_trials)
            rate = n_success / n_trials
        else:
            rate, low, high = st.seed_bootstrap_interval(stack(scores))
        return ScoreEstimate(n_success, n_trials, rate, low, high, tuple(float(o.mean()) for o in scores))

    def interval_name(self, n_seeds: int) -> str:
        return "Wilson 95%" if n_seeds == 1 else "bootstrap 95% (seeds x ICs)"

    def compare_agents(self, a: np.ndarray, b: np.ndarray) -> st.AgentComparison:
        return st.compare_proportions(int(a.sum()), a.size, int(b.sum()), b.size)

    def compare_methods(self, a: np.ndarray, b: np.ndarray) -> st.MethodComparison:
        return st.compare_paired_rates(a, b)

    def compare_pooled(self, a: np.ndarray, b: np.ndarray, n_trials: int) -> st.PooledComparison:
        return st.compare_pooled_rates(a, b, n_trials)

    def pooled_floor(self, b: np.ndarray, n_trials: int) -> float:
        from benchmark.stats import power as pw  # imported by the claims only (a worker never needs it)

        return pw.pooled_difference_sd(b.mean(axis=0), n_trials, 0.0)  # binomial noise alone

    def agent_p(self, comparison: st.AgentComparison) -> float:
        return comparison.p_exact

    def agent_signed(self, comparison: st.AgentComparison) -> tuple[float, float]:
        return comparison.z, comparison.p_z

    def agent_difference(self, comparison: st.AgentComparison) -> float:
        return comparison.success_a / comparison.trials_a - comparison.success_b / comparison.trials_b

    def agent_label(self, comparison: st.AgentComparison, stars: Callable[[float], str], p: float) -> str:
        return f"z {stars(comparison.p_z)} / B {stars(p)}"

    def protocol(self, n_ics: int, n_trials: int) -> str:
        return f"{n_ics} initial conditions x {n_trials} trials = {n_ics * n_trials} per agent"


class Return(ScoreKind):
    """The episode return (the sum of the env's rewards; success too where the env reports it): means with
    bootstrap intervals, Welch's t per agent, the paired t over seeds per method, the D4RL score beside."""

    name = "return"
    label = "mean episode return"
    column = "return"
    binary = False
    ylim = None
    tables = "reports.return_tables"
    agent_type = st.AgentReturnComparison
    agent_test = st.WELCH_TEST
    agent_letter = "W"
    protocol_note = ("A task scored by return (an external gymnasium env) is evaluated on a fixed list of reset seeds "
                     "derived from the task and the evaluation seed, the same for every agent, and scored by the sum "
                     "of the env's rewards per episode.")
    curve_lead = "Mean episode return against the number of demonstrations, one panel per task. Agents: {shown}. "
    curve_lines = ("Lines: mean return (over training seeds {seeds} where several); bands: percentile bootstrap over "
                   "episodes for one seed, over seeds and episodes for several (faint dots: single seeds); stars by "
                   "Welch's t-test (W) for one seed, the seed t-test over seeds for several. ")
    seed_means = True
    differences_of_differences = True  # the success test's binomial floor is for one difference of rates

    def trial_return(self, ret: float | None) -> float | None:
        return ret

    def evaluation_fields(self, returns: np.ndarray) -> dict[str, float]:
        return {"mean_return": float(returns.mean()) if returns.size else 0.0}

    def summary(self, returns: np.ndarray) -> str:
        return f"mean return {self.evaluation_fields(returns)['mean_return']:.1f} over {returns.size} episodes"

    def episode_fields(self, ret: float | None) -> dict[str, float]:
        return {"sum_reward": ret}  # LeRobot's name for the return

    def aggregated_fields(self, returns: np.ndarray) -> dict[str, Any]:
        mean, low, high = st.agent_interval(returns)  # the interval of `cell_metrics`
        return {"avg_sum_reward": mean, "sum_reward_ci_low": low, "sum_reward_ci_high": high,
                "sum_reward_ci": "percentile bootstrap 95% over episodes"}

    def cell_metrics(self, returns: np.ndarray, reference: tuple[float, float] | None) -> dict[str, float]:
        """names.RETURN_METRICS; the D4RL score only with reference returns."""
        values = np.asarray(returns, dtype=float)
        mean, low, high = st.agent_interval(values)
        out = {names.M_MEAN_RETURN: mean, names.M_RETURN_STD: float(values.std()), names.M_RETURN_CI_LOW: low,
               names.M_RETURN_CI_HIGH: high}
        if reference is not None:
            out[names.M_D4RL_SCORE] = float(st.normalized(mean, reference))
        return out

    def cell_score(self, metrics: Mapping[str, float]) -> tuple[float, int]:
        episodes = float(metrics.get(names.M_N_TRIALS, math.nan))
        return float(metrics[names.M_MEAN_RETURN]), int(episodes) if math.isfinite(episodes) else 0

    def estimate(self, scores: Sequence[np.ndarray]) -> ScoreEstimate:
        returns = stack(scores).reshape(len(scores), -1)  # [seeds, episodes]
        mean, low, high = st.agent_interval(returns[0]) if len(scores) == 1 else st.seed_interval(returns)
        return ScoreEstimate(0, int(returns.size), mean, low, high, tuple(float(r) for r in returns.mean(1)))

    def interval_name(self, n_seeds: int) -> str:
        return "bootstrap 95% (episodes)" if n_seeds == 1 else "bootstrap 95% (seeds x episodes)"

    def compare_agents(self, a: np.ndarray, b: np.ndarray) -> st.AgentReturnComparison:
        return st.compare_means(np.ravel(a), np.ravel(b))

    def compare_methods(self, a: np.ndarray, b: np.ndarray) -> st.MethodComparison:
        return st.compare_paired_means(a.reshape(len(a), -1), b.reshape(len(b), -1))

    def compare_pooled(self, a: np.ndarray, b: np.ndarray, n_trials: int) -> st.PooledComparison:
        return st.compare_pooled_means(a, b)

    def agent_p(self, comparison: st.AgentReturnComparison) -> float:
        return comparison.p

    def agent_signed(self, comparison: st.AgentReturnComparison) -> tuple[float, float]:
        return comparison.difference, comparison.p

    def agent_difference(self, comparison: st.AgentReturnComparison) -> float:
        return comparison.difference

    def agent_label(self, comparison: st.AgentReturnComparison, stars: Callable[[float], str], p: float) -> str:
        return f"W {stars(p)}"

    def protocol(self, n_ics: int, n_trials: int) -> str:
        return f"{n_ics * n_trials} episodes per agent, one per fixed reset seed, scored by episode return"


SUCCESS = Success()
RETURN = Return()

SCORE_KINDS: Registry[ScoreKind] = Registry("score_kinds", "score kind", check=is_instance(ScoreKind))


def get_score_kind(name: str) -> ScoreKind:
    """The score kind of that name (a task's `score_kind`), from the registry."""
    return SCORE_KINDS.load(name)


def kind_of_comparison(comparison: object | None) -> ScoreKind:
    """The kind whose `compare_agents` gives `comparison` (None: success, the default kind). The type must be
    the kind's own, not a subclass of another's: a plugin kind may extend a shipped kind's comparison."""
    if comparison is not None:
        for kind in SCORE_KINDS.values():
            if type(comparison) is kind.agent_type:
                return kind
    return get_score_kind(SUCCESS.name)
