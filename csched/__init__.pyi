"""Static interface of the csched core (csched/__init__.py loads these names lazily)."""

from .artifact import FORMAT_NAME, FORMAT_VERSION, PolicyArtifact, load_policy, save_policy
from .controllers import (
    DEFAULT_GAINS,
    all_forces,
    controller_force,
    controller_force_one,
    linear_force,
    sliding_mode_force,
)
from .csnn import CSNNScheduler, load_csnn
from .design import discrete_lqr, discretise, linearise
from .errors import (
    ConfigError,
    CschedError,
    DeadlineError,
    InputError,
    OperationError,
    PolicyFileError,
)
from .initial import (
    BENCHMARK_N,
    BENCHMARK_SEED,
    REFERENCE_IC,
    benchmark_ics,
    box_ics,
    load_ics,
    radius_ics,
    save_ics,
)
from .metrics import Summary, raw_costs, summarize, switches
from .observation import OBS_NAMES, observe
from .params import (
    CONTROLLERS,
    FORCE_WEIGHTS,
    LQR,
    SCHEDULER_WEIGHTS,
    SM,
    VF,
    ControllerGains,
    CostParams,
    PlantParams,
    PreferenceParams,
    RewardWeights,
)
from .plant import DEFAULT_PLANT, as_states, failed, step, step_one
from .policy import PolicyScheduler, SchedulerPolicy
from .reward import preference_probs, preference_scores, shaped_reward
from .rollout import Trajectory, rollout
from .schedulers import (
    NO_INDEX,
    ConstantScheduler,
    PreferenceScheduler,
    Scheduler,
    held_choice,
)

__version__: str

__all__ = [
    "BENCHMARK_N",
    "BENCHMARK_SEED",
    "CONTROLLERS",
    "DEFAULT_GAINS",
    "DEFAULT_PLANT",
    "FORCE_WEIGHTS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "LQR",
    "NO_INDEX",
    "OBS_NAMES",
    "REFERENCE_IC",
    "SCHEDULER_WEIGHTS",
    "SM",
    "VF",
    "CSNNScheduler",
    "ConfigError",
    "ConstantScheduler",
    "ControllerGains",
    "CostParams",
    "CschedError",
    "DeadlineError",
    "InputError",
    "OperationError",
    "PlantParams",
    "PolicyArtifact",
    "PolicyFileError",
    "PolicyScheduler",
    "PreferenceParams",
    "PreferenceScheduler",
    "RewardWeights",
    "Scheduler",
    "SchedulerPolicy",
    "Summary",
    "Trajectory",
    "all_forces",
    "as_states",
    "benchmark_ics",
    "box_ics",
    "controller_force",
    "controller_force_one",
    "discrete_lqr",
    "discretise",
    "failed",
    "held_choice",
    "linear_force",
    "linearise",
    "load_csnn",
    "load_ics",
    "load_policy",
    "observe",
    "preference_probs",
    "preference_scores",
    "radius_ics",
    "raw_costs",
    "rollout",
    "save_ics",
    "save_policy",
    "shaped_reward",
    "sliding_mode_force",
    "step",
    "step_one",
    "summarize",
    "switches",
]
