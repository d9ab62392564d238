"""csched.trainer: Gymnasium envs, the batched VecEnv, and (as they land) trainers and evaluation."""

from .batch import CartPoleBatch
from .envs import (
    FORCE_ENV_ID,
    SCHEDULER_ENV_ID,
    CartPoleForceEnv,
    CartPoleSchedulerEnv,
    register_envs,
)
from .vecenv import BatchedCartPoleVecEnv

register_envs()

__all__ = [
    "FORCE_ENV_ID",
    "SCHEDULER_ENV_ID",
    "BatchedCartPoleVecEnv",
    "CartPoleBatch",
    "CartPoleForceEnv",
    "CartPoleSchedulerEnv",
    "register_envs",
]
