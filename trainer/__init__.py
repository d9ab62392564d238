"""csched.trainer: the trainers (CEM, CMA-ES, SB3 PPO/A2C/DQN, CSNN, DAgger oracle distillation),
their config, Gymnasium envs, the batched VecEnv and the curriculum. The benchmark and the
oracle are `csched.evaluation`.

Every trainer has the shape of `Trainer`: `learn(budget, callback) -> self`, `predict(obs)`,
`save(path) -> Path`, `load(path, config)`. Names load on first use (lazy_loader), so
`csched-train` checks its flags and paths before torch or stable-baselines3 are imported.

    config = resolve_config(read_toml("configs/cem.toml"), {"seed": 1})
    trainer = make_trainer(config).learn(Budget(seconds=300))
    trainer.save("policy.pt")
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "base": ["Trainer"],
        "batch": ["CartPoleBatch"],
        "budget": ["Budget", "parse_duration"],
        "callbacks": ["Callback", "CallbackList", "ProgressBar"],
        "cem": ["CEM"],
        "cmaes": ["CMAES"],
        "config": ["resolve_config"],
        "csnn": ["CSNNTrainer"],
        "curriculum": ["GenerationCurriculum", "SuccessCurriculum"],
        "dagger": ["DAggerTrainer"],
        "envs": [
            "FORCE_ENV_ID",
            "SCHEDULER_ENV_ID",
            "CartPoleForceEnv",
            "CartPoleSchedulerEnv",
            "register_envs",
        ],
        "errors": ["TrainingConfigError", "TrainingError"],
        "es": ["ESTrainer"],
        "factory": ["make_trainer", "trainer_class"],
        "population": ["PopulationEvaluator", "PopulationScheduler"],
        "recorded_config": ["config_layer_from_file"],
        "sb3": ["SB3Trainer", "to_scheduler_policy"],
        "sections": [
            "PRESETS",
            "BudgetSettings",
            "CSNNSettings",
            "CurriculumSettings",
            "DAggerSettings",
            "ESSettings",
            "SB3Settings",
            "SuccessCurriculumSettings",
            "TrainConfig",
        ],
        "training_log": ["TrainingLog"],
        "vecenv": ["BatchedCartPoleVecEnv"],
    },
)
