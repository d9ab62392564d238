"""csched.trainer: Gymnasium envs, the batched VecEnv, trainers, and the evaluation benchmark."""

from .batch import CartPoleBatch
from .envs import (
    FORCE_ENV_ID,
    SCHEDULER_ENV_ID,
    CartPoleForceEnv,
    CartPoleSchedulerEnv,
    register_envs,
)
from .evaluate import (
    EvalResult,
    evaluate,
    format_table,
    load_scheduler,
    load_schedulers,
    to_json,
)
from .oracle import OracleScheduler
from .scenarios import disturbance_study, noise_study
from .vecenv import BatchedCartPoleVecEnv

register_envs()

__all__ = [
    "FORCE_ENV_ID",
    "SCHEDULER_ENV_ID",
    "BatchedCartPoleVecEnv",
    "CartPoleBatch",
    "CartPoleForceEnv",
    "CartPoleSchedulerEnv",
    "EvalResult",
    "OracleScheduler",
    "disturbance_study",
    "evaluate",
    "format_table",
    "load_scheduler",
    "load_schedulers",
    "noise_study",
    "register_envs",
    "to_json",
]
