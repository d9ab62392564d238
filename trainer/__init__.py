"""csched.trainer: Gymnasium envs, the batched VecEnv, trainers, and the evaluation benchmark."""

from .batch import CartPoleBatch
from .budget import Budget, parse_duration
from .callbacks import Callback, CallbackList, ProgressBar
from .cem import CEM, CEMConfig
from .cmaes import CMAES, CMAESConfig
from .csnn import CSNNScheduler, CSNNTrainer, load_csnn
from .curriculum import GenerationCurriculum, SuccessCurriculum
from .envs import (
    FORCE_ENV_ID,
    SCHEDULER_ENV_ID,
    CartPoleForceEnv,
    CartPoleSchedulerEnv,
    register_envs,
)
from .errors import TrainingError
from .es import ESConfig, ESTrainer
from .evaluate import (
    EvalResult,
    evaluate,
    format_table,
    load_scheduler,
    load_schedulers,
    to_json,
)
from .oracle import OracleScheduler
from .population import PopulationEvaluator, PopulationScheduler
from .sb3 import SB3Trainer, to_scheduler_policy
from .scenarios import disturbance_study, noise_study
from .training_log import TrainingLog
from .vecenv import BatchedCartPoleVecEnv

register_envs()

__all__ = [
    "CEM",
    "CMAES",
    "FORCE_ENV_ID",
    "SCHEDULER_ENV_ID",
    "BatchedCartPoleVecEnv",
    "Budget",
    "CEMConfig",
    "CMAESConfig",
    "CSNNScheduler",
    "CSNNTrainer",
    "Callback",
    "CallbackList",
    "CartPoleBatch",
    "CartPoleForceEnv",
    "CartPoleSchedulerEnv",
    "ESConfig",
    "ESTrainer",
    "EvalResult",
    "GenerationCurriculum",
    "OracleScheduler",
    "PopulationEvaluator",
    "PopulationScheduler",
    "ProgressBar",
    "SB3Trainer",
    "SuccessCurriculum",
    "TrainingError",
    "TrainingLog",
    "disturbance_study",
    "evaluate",
    "format_table",
    "load_csnn",
    "load_scheduler",
    "load_schedulers",
    "noise_study",
    "parse_duration",
    "register_envs",
    "to_json",
    "to_scheduler_policy",
]
