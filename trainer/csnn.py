"""The CSNN baseline's trainer (docs/model.md §7, refs [13, 14]): one cost-to-go net per
controller, fitted to discounted costs of random trajectories of that controller. The nets, the
switch rule and the file format live in `csched.csnn`, so evaluation reads CSNN files without
loading the trainer."""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

import csched as c
from csched.csnn import COST_DIAG, CostToGoNet, CSNNScheduler, load_csnn, save_csnn

from .base import Trainer
from .budget import Budget
from .callbacks import CallbackLike, as_callback
from .sections import TrainConfig
from .validation import validation_ics


def discounted_costs(traj: c.Trajectory, delta: float) -> np.ndarray:
    """(N, K+1) cost-to-go G_k = q_k + delta G_{k+1}, q = s^T diag(1,1,5,1) s (frozen after fail)."""
    q = (traj.states**2) @ np.asarray(COST_DIAG)
    g = np.empty_like(q)
    g[:, -1] = q[:, -1] / (1.0 - delta)  # the tail as if the last state persisted
    for k in range(q.shape[1] - 2, -1, -1):
        g[:, k] = q[:, k] + delta * g[:, k + 1]
    return g


def make_dataset(
    index: int,
    trajectories: int,
    rng: np.random.Generator,
    delta: float = 0.5,
    samples_per_trajectory: int = 20,
    steps: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """States and cost-to-go targets from `trajectories` random episodes of controller `index`."""
    ics = c.radius_ics(trajectories, 1.0, rng)
    traj = c.rollout(ics, c.ConstantScheduler(index), steps=steps)
    g = discounted_costs(traj, delta)
    k = rng.integers(0, traj.states.shape[1] - 1, (trajectories, samples_per_trajectory))
    rows = np.repeat(np.arange(trajectories), samples_per_trajectory)
    return traj.states[rows, k.ravel()], g[rows, k.ravel()]


class CSNNTrainer(Trainer):
    """Dataset per controller, then epochs of Adam on log(1 + cost); one record per epoch."""

    family = "csnn"
    x_key = "epoch"
    score_key = "loss"
    curve_keys = ("loss", "val_fail_rate")
    log_fields = (
        "epoch",
        "elapsed_s",
        "loss",
        "loss_sm",
        "loss_vf",
        "loss_lqr",
        "val_fail_rate",
        "val_cost",
        "difficulty",
    )

    def __init__(
        self,
        config: TrainConfig,
        nets: list[CostToGoNet] | None = None,
        resumed: Mapping[str, Any] | None = None,
        steps: int | None = None,
    ) -> None:
        super().__init__(config, resumed)
        cs = config.csnn
        self.trajectories, self.delta, self.steps = cs.trajectories, cs.delta, steps
        self.hidden = config.hidden[0]
        torch.manual_seed(self.seed)
        self.nets = nets or [CostToGoNet(self.hidden) for _ in c.CONTROLLERS]
        self.epoch = int((resumed or {}).get("generations", 0))
        self.elapsed_s = float((resumed or {}).get("elapsed_s", 0.0))
        self.validation_set = validation_ics(cs.validation_ics)
        self.data: list[tuple[torch.Tensor, torch.Tensor]] | None = None

    @classmethod
    def load(cls, path: str | Path, config: TrainConfig | None = None) -> CSNNTrainer:
        """Continue training the nets of a CSNN file (the data set is drawn again from the seed)."""
        sched = load_csnn(path)
        width = int(sched.nets[0].hidden)
        config, resumed = cls.check_saved(path, sched.trainer, "index", (width, width), config)
        return cls(config, sched.nets, {**resumed, "sha256": sched.sha256})

    def progress_start(self) -> int:
        return self.epoch

    def _dataset(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        rng = np.random.default_rng(self.seed)
        out = []
        for i in range(len(c.CONTROLLERS)):
            x, g = make_dataset(i, self.trajectories, rng, self.delta, steps=self.steps)
            out.append(
                (
                    torch.as_tensor(x, dtype=torch.float32),
                    torch.as_tensor(np.log1p(g), dtype=torch.float32),
                )
            )
        return out

    def learn(self, budget: Budget, callback: CallbackLike = None) -> CSNNTrainer:
        """Generate the data once, then train (budget generations = epochs, or seconds)."""
        cb = as_callback(callback)
        torch.set_num_threads(1)
        gen = torch.Generator().manual_seed(self.seed)
        every = self.config.csnn.validate_every
        with self.learning(cb, self._validate) as t0:
            if self.data is None:
                self.data = self._dataset()
            opts = [torch.optim.Adam(n.parameters(), lr=1e-3) for n in self.nets]
            epoch0 = self.epoch
            while not (
                reasons := budget.reasons(
                    time.perf_counter() - t0, self.epoch - epoch0, unit="epoch"
                )
            ):
                losses = [
                    self._epoch(n, o, d, gen)
                    for n, o, d in zip(self.nets, opts, self.data, strict=True)
                ]
                self.epoch += 1
                rec: dict[str, Any] = {
                    "epoch": self.epoch,
                    "elapsed_s": self.elapsed_s + time.perf_counter() - t0,
                    "loss": float(np.mean(losses)),
                    "difficulty": 1.0,
                    **{f"loss_{n.lower()}": v for n, v in zip(c.CONTROLLERS, losses, strict=True)},
                }
                if every and self.epoch % every == 0:
                    rec.update(self._validate())
                if not self.emit(cb, rec):
                    reasons = {"callback": "a callback returned False"}
                    break
            self.stop_reasons = reasons
        if self.keeper.best:
            for net, state in zip(self.nets, self.keeper.best["payload"], strict=True):
                net.load_state_dict(state)
        return self

    @staticmethod
    def _epoch(
        net: CostToGoNet,
        opt: torch.optim.Optimizer,
        data: tuple[torch.Tensor, torch.Tensor],
        gen: torch.Generator,
    ) -> float:
        x, y = data
        perm = torch.randperm(len(x), generator=gen)
        total = 0.0
        net.train()
        for start in range(0, len(x), 1024):
            idx = perm[start : start + 1024]
            opt.zero_grad()
            loss = torch.mean((net(x[idx]) - y[idx]) ** 2)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        net.eval()
        return total / len(x)

    def scheduler(self) -> CSNNScheduler:
        return CSNNScheduler(self.nets)

    def _validate(self) -> dict[str, float]:
        if not len(self.validation_set):
            return {}
        s = c.summarize(c.rollout(self.validation_set, self.scheduler()))
        val = {"val_fail_rate": float(s.fail_rate), "val_cost": float(s.mean_cost)}
        states = [{k: v.detach().clone() for k, v in n.state_dict().items()} for n in self.nets]
        self.keeper.offer(states, val, epoch=self.epoch)
        return val

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Indices for observations (N, 5) (the state is recovered from the observation map)."""
        o = np.asarray(obs, dtype=np.float64)
        p = c.DEFAULT_PLANT
        states = np.stack(
            (
                o[:, 0] * p.x_max,
                o[:, 1] * p.v_max,
                np.arctan2(o[:, 3], o[:, 2]),
                o[:, 4] * p.dtheta_max,
            ),
            axis=1,
        )
        return np.asarray(self.scheduler()(states))

    def trainer_info(self) -> dict[str, Any]:
        return {
            **self.common_info(),
            "generations": self.epoch,
            "elapsed_s": round(self.elapsed_s, 2),
        }

    def save(self, path: str | Path) -> Path:
        """Write the csched-csnn file atomically (`csched.csnn.save_csnn`); returns its path."""
        save_csnn(path, self.nets, self.trainer_info())
        return Path(path)
