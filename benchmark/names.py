"""Every name the MLflow record uses: experiments, params, metrics, tags and artifacts.

This module is the contract between the runner (which writes the record) and the reports and users
(which read it). Change a name here and nowhere else.
"""

from __future__ import annotations

import re

# --- experiments and runs -------------------------------------------------------------------------
# A study's, an experiment's and a claim's name, a cell id: letters, digits, "_" and "-", whole (full match:
# no trailing newline, NUL, path separator or ".."), so none can lead a path out of a store or an export.
PLAIN_NAME = re.compile(r"[A-Za-z0-9_-]{1,200}")
PLAIN_NAME_RULE = "letters, digits, '_' and '-' (1 to 200)"


def is_plain_name(value: object) -> bool:
    return isinstance(value, str) and PLAIN_NAME.fullmatch(value) is not None


RUN_KIND = "ccil_bench.kind"  # tag on every run: one of the RUN_KIND_* values
RUN_KIND_PARENT = "study"  # one parent run per `benchmark run` invocation
RUN_KIND_CELL = "cell"  # one child run per cell (trained + evaluated agent, or dynamics-only)
RUN_KIND_REPORT = "report"  # the one run per experiment that holds the latest report
PARENT_RUN_ID = "mlflow.parentRunId"  # MLflow's own tag for nesting
T_EXPERIMENT_KIND = "mlflow.experimentKind"  # MLflow's own experiment tag: which UI view opens (before 3.18)
EXPERIMENT_KIND = "custom_model_development"  # the classic runs table, not the GenAI (traces) view
T_SAVED_VIEW_PREFIX = "mlflow.sharedViewState."  # MLflow's own experiment tags: its saved views (by id)
SAVED_VIEW_ID = "ccil-bench-compare"  # the study's comparison view (benchmark.record.saved_view)
# A robot study (benchmark.study.trials): one run of this kind holds its plan, every outcome as it is
# entered (tag T_TRIAL_PREFIX + the sheet's row, zero-padded), the blinding key and, once over, the decision;
# then one finished policy-kind cell run per agent (its trials.csv) for the report.
RUN_KIND_TRIALS = "trials"
T_TRIAL_PREFIX = "ccil_bench.trial/"  # + "0007": JSON {code, success, note, at} of the sheet's row 7
T_BLIND_KEY = "ccil_bench.blind_key"  # JSON {code: agent}: drawn once, never shown before the decision
T_TRIALS_DECISION = "ccil_bench.trials_decision"  # JSON of the sequential test's Decision, once it is over

# --- params of a cell run ------------------------------------------------------------------------
P_TASK = "task"
P_TASK_VERSION = "task_version"
P_METHOD = "method"
P_METHOD_VERSION = "method_version"
P_NUM_DEMOS = "num_demos"
P_SEED = "seed"
P_DATA_SEED = "data_seed"
P_EVAL_SEED = "eval_seed"
P_CELL_KIND = "cell_kind"  # one of the CELL_KIND_* values
P_EVAL_NOISE = "eval_noise"  # the protocol's evaluation noise (tasks.eval_noise): none | mix
P_EVAL_NOISE_SIZE = "eval_noise_size"  # its size n (0 for none)
P_EVAL_EPISODES = "eval_episodes"  # episodes of a plan of chosen length (benchmark.study.protocol.check_episodes)
P_MUJOCO = "mujoco"  # the MuJoCo version a cell was evaluated in, where its study names one (not the project's)
CELL_KIND_AGENT = "agent"  # a trained and evaluated policy; any other kind is a method stage's name
CELL_KIND_POLICY = "policy"  # a policy from elsewhere (a study's `policies`, module:factory), evaluated only
# Hyperparameters are logged under their own names (the fields of the method's config dataclass), e.g.
# "train_steps", "hidden_sizes"; a method's own ones are named in its module (baselines.ccil.P_LIPSCHITZ).
CELL_PARAMS = (P_TASK, P_TASK_VERSION, P_METHOD, P_METHOD_VERSION, P_NUM_DEMOS, P_SEED, P_DATA_SEED,
               P_EVAL_SEED, P_CELL_KIND)

# --- metrics of a cell run -----------------------------------------------------------------------
M_SUCCESS_RATE = "success_rate"
M_N_SUCCESS = "n_success"
M_N_TRIALS = "n_trials"
M_CI_LOW = "success_ci_low"  # Wilson 95%
M_CI_HIGH = "success_ci_high"
M_TRAIN_SECONDS = "train_seconds"
M_TRAIN_GROUP_SIZE = "train_group_size"  # agents trained together with this one (benchmark.study.groups), itself included
M_EVAL_SECONDS = "eval_seconds"
M_WALL_SECONDS = "wall_seconds"  # on an invocation run: its wall time
SHARED_PREFIX = "shared_"  # on an invocation run: shared_<phase>_seconds, shared_<phase>_jobs (datasets, stages)
# A method's own metrics (CCIL's label counts, ...) are named in its declaration: `Method.metrics`.
M_TRAIN_LOSS_PREFIX = "train_loss/"  # step metrics: one curve per training loop of a cell (loss_metric)
M_HELDOUT_LOSS_PREFIX = "heldout_loss/"  # step metrics: a loop's loss on held-out demos (holdout_fraction > 0)
# The cell's last training loop (its policy's), summarised from its curves (benchmark.study.progress.curve_metrics):
M_FINAL_TRAIN_LOSS = "final_train_loss"  # the curve's last point (mean minibatch loss of its last interval)
M_FINAL_HELDOUT_LOSS = "final_heldout_loss"  # only where demos were held out
M_LOSS_TAIL_IMPROVEMENT = "loss_tail_improvement"  # relative improvement over the last 20% of training
M_LOSS_FLATTENED = "loss_flattened"  # 1 = training had flattened by the rule of curve_metrics, 0 = not
CURVE_METRICS = (M_FINAL_TRAIN_LOSS, M_FINAL_HELDOUT_LOSS, M_LOSS_TAIL_IMPROVEMENT, M_LOSS_FLATTENED)
# tasks scored by return (tasks.family score_kind "return")
M_MEAN_RETURN = "mean_return"  # mean episode return over the evaluation plan
M_RETURN_STD = "return_std"  # standard deviation over episodes
M_RETURN_CI_LOW = "return_ci_low"  # bootstrap 95% over episodes (benchmark.stats.statistics.agent_interval)
M_RETURN_CI_HIGH = "return_ci_high"
M_D4RL_SCORE = "d4rl_score"  # 100 (R - random) / (expert - random), the task's reference returns (if it has any)
RETURN_METRICS = (M_MEAN_RETURN, M_RETURN_STD, M_RETURN_CI_LOW, M_RETURN_CI_HIGH, M_D4RL_SCORE)
EVAL_METRICS = (M_SUCCESS_RATE, M_N_SUCCESS, M_N_TRIALS, M_CI_LOW, M_CI_HIGH)


def loss_metric(what: str) -> str:
    """The step metric of one training loop's loss, e.g. "train_loss/dynamics_model", "train_loss/bc_policy"."""
    return M_TRAIN_LOSS_PREFIX + _slug(what)


def heldout_metric(what: str) -> str:
    """The step metric of one training loop's held-out loss, e.g. "heldout_loss/bc_policy"."""
    return M_HELDOUT_LOSS_PREFIX + _slug(what)


def _slug(what: str) -> str:
    return "_".join("".join(c if c.isalnum() else " " for c in what).split())


# --- tags ------------------------------------------------------------------------------------------
T_STUDY = "ccil_bench.study"
T_CELL_ID = "cell_id"
T_PAIRED_BC_CELL_ID = "paired_bc_cell_id"  # empty on BC cells and dynamics cells
T_STATUS = "ccil_bench.status"  # "finished" or "failed"; a cell counts as done only when "finished"
T_ERROR = "ccil_bench.error"  # the error message of a failed cell
T_GIT_COMMIT = "git_commit"
T_PACKAGE_VERSIONS = "package_versions"  # JSON {package: version}
T_DATASET_SHA256 = "dataset_sha256"
T_DATA_SOURCE = "data_source"  # tasks.sources: expert, ccil_pickle, minari, robomimic
T_DATA_PATH = "data_path"  # a fixed data file as the study gave it ("" for the expert)
T_MACHINE = "machine"
T_NUMERICS = "numerics"  # JSON: what could change the numbers in the worker (baselines.numerics.describe)
T_PLATFORM = "numerics.platform"  # the identity contract's key (baselines.numerics.platform_fingerprint)
T_EXPERIMENTS = "ccil_bench.experiments"  # comma-separated names of the study's experiments the cell belongs to
T_ANALYSIS = "ccil_bench.analysis"  # the identity of the study file's [analysis] the cell was run under
T_POLICY = "ccil_bench.policy"  # on a policy cell: JSON of what identifies it (benchmark.study.policy_factory)
T_POLICY_MODULES = "ccil_bench.allowed_policy_modules"  # on a parent run: the modules --allow-policy-module allowed
T_VIDEO_ERROR = "ccil_bench.video_error"  # why no rollout video was recorded (rendering unavailable)
T_STUDY_FILE = "ccil_bench.study_file"  # on the parent run: the study file's path
T_HEARTBEAT = "ccil_bench.heartbeat"  # on a live parent run: its driver's clock (unix seconds), renewed often
T_ORDER = "ccil_bench.order"  # on a cell run: its place in the saved view (benchmark.record.saved_view.order_key)
T_CLAIM_HOLDER = "ccil_bench.claim_holder"  # on a claim: the parent run id of the invocation running the cell
CLAIM_PREFIX = ".ccil_bench_claims"  # claims are deleted (hidden) experiments "<prefix>/<study>/<cell id>/<n>"
STATUS_KILLED = "killed"  # a cell run left unfinished by an interrupted invocation, closed by the next one
STATUS_FINISHED = "finished"
STATUS_FAILED = "failed"

# --- artifacts (paths inside a run's artifact root) ---------------------------------------------------
A_TRIALS_CSV = "trials.csv"  # 48 rows: ic, trial, success, steps
A_POLICY = "policy.pt"  # the policy file (baselines' format)
A_DIAGNOSTICS = "ccil_diagnostics.npz"  # CCIL diagnostics (documented array names in baselines.ccil)
A_CELL_CONFIG = "cell_config.json"  # the resolved cell configuration
A_VIDEO = "rollout.mp4"  # a rollout video of a few trials
A_STUDY_FILE = "study.toml"  # on the parent run: the study file as run
A_REPORT_PDF = "report.pdf"  # on the report run
A_FIGURES_DIR = "figures"  # on the report run: <figure>.png and <figure>.pdf
