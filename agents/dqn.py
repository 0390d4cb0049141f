"""DQN and Double DQN (TorchRL 0.14) choosing the patrol's next block.

Read top to bottom: the Q-network, the loss and target network, the
exploration, the replay buffer, then the loop that acts, stores and learns.
Defaults are the study's Table 3 (``agents/configs/dqn.yaml``, ``ddqn.yaml``).

Masks everywhere: the Q-values of exits a junction does not have are filled
with ``finfo.min`` before every argmax — when acting (``QValueActor(...,
action_mask_key=)``), when exploring (``EGreedyModule(..., action_mask_key=)``
draws valid actions only) and in the bootstrap target, since the replay
buffer stores ``("next", "action_mask")`` and the target network's max is
taken over the next junction's valid exits. The dwell slot is always valid,
so no state has an all-False mask.

Semi-MDP: with ``semi_mdp.enabled`` each transition carries
``steps_to_next_obs = elapsed_s / τ`` and TorchRL's TD(0) estimator discounts
by γ^(Δt/τ); off, it is γ per decision (the study's setting).
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Categorical, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate, ValueEstimators

from agents import checkpoint, demonstrations
from agents.collect import Transition, Workers, stack_transitions
from agents.config import DQNConfig
from agents.training import (
    Progress,
    Throughput,
    base_state,
    episode_row,
    next_episodes,
    open_log,
    probe_layout,
    resume_state,
    rng_state,
    seed_everything,
    set_rng_state,
    tick,
)


def make_qnet(layout: dict[str, Any], cfg: DQNConfig) -> QValueActor:
    """MLP (128-64 ReLU by default) from observation to one Q-value per action, masked."""
    mlp = MLP(
        in_features=layout["obs_dim"],
        out_features=layout["n_actions"],
        num_cells=cfg.model.hidden,
        activation_class=nn.ReLU,
    )
    return QValueActor(
        TensorDictModule(mlp, in_keys=["observation"], out_keys=["action_value"]),
        in_keys=["observation"],
        spec=Categorical(layout["n_actions"]),
        action_mask_key="action_mask",
    )


def make_loss(qnet: QValueActor, cfg: DQNConfig) -> tuple[DQNLoss, HardUpdate | SoftUpdate]:
    loss = DQNLoss(
        qnet,
        loss_function=cfg.loss.loss_function,
        delay_value=True,
        double_dqn=cfg.loss.double_dqn,  # DDQN: the online net picks a', the target net rates it
        action_space=qnet.spec,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=cfg.loss.gamma)
    if cfg.loss.target_update == "hard":
        updater: HardUpdate | SoftUpdate = HardUpdate(
            loss, value_network_update_interval=cfg.loss.hard_update_every
        )
    elif cfg.loss.target_update == "soft":
        updater = SoftUpdate(loss, tau=cfg.loss.soft_tau)
    else:
        raise ValueError(
            f"loss.target_update must be 'hard' or 'soft', not {cfg.loss.target_update!r}"
        )
    return loss, updater


def margin_loss(qnet: QValueActor, batch: TensorDict, margin: float) -> torch.Tensor:
    """DQfD's large-margin loss (Hester et al. 2018) on demonstration transitions:
    max_a [Q(s, a) + l(a_E, a)] − Q(s, a_E), l = ``margin`` for a ≠ a_E, 0 for a_E, the max
    over the state's valid actions — zero once the demonstrator's action leads every other
    by the margin. ``QValueActor`` fills invalid actions' values with ``finfo.min``."""
    q = qnet(batch.select("observation", "action_mask").clone())["action_value"]  # masked
    demo = batch["action"].long().reshape(-1, 1)
    bonus = torch.full_like(q, margin).scatter(-1, demo, 0.0)
    return ((q + bonus).amax(-1) - q.gather(-1, demo).squeeze(-1)).mean()


def greedy_agreement(qnet: QValueActor, demos: TensorDict) -> float:
    """The share of demonstration states where the greedy action is the demonstrator's."""
    with torch.no_grad():
        acts = qnet(demos.select("observation", "action_mask").clone())["action"]
    return float((acts.reshape(-1) == demos["action"].reshape(-1)).float().mean())


def make_explorer(qnet: QValueActor, cfg: DQNConfig) -> EGreedyModule:
    e = cfg.exploration
    return EGreedyModule(
        qnet.spec,
        eps_init=e.eps_start,
        eps_end=e.eps_end,
        annealing_num_steps=e.anneal_frames,
        action_mask_key="action_mask",
    )


IMITATION = "imitation.pt"
"""the policy right after pre-training on the demonstrations (the warm start's starting point)"""


def updates_due(cfg: DQNConfig, frames: int) -> int:
    """Gradient updates owed after ``frames`` decisions: ``optim.utd`` per decision from
    ``learning_starts`` on, the first at ``learning_starts`` itself (utd 0.25: one every 4;
    the ratio is read as the nearest fraction with a denominator up to 1 000, so 1/3 is
    one update every 3 decisions, not a float's 0.333…)."""
    start = cfg.buffer.learning_starts
    if frames < start:
        return 0
    return int((frames - start) * Fraction(cfg.optim.utd).limit_denominator(1000)) + 1


def train(cfg: DQNConfig, run_dir: str | Path, *, resume: bool = False) -> Path:
    """Train DQN or Double DQN into ``run_dir``; returns the final ``policy.pt``."""
    run_dir = Path(run_dir)
    seed_everything(cfg.seed)
    layout = probe_layout(cfg)
    qnet = make_qnet(layout, cfg)
    loss, target_updater = make_loss(qnet, cfg)
    optim = torch.optim.Adam(loss.parameters(), lr=cfg.optim.lr)
    explorer = make_explorer(qnet, cfg)
    policy = TensorDictSequential(qnet, explorer)
    ws = cfg.warm_start
    demo_buffer, keys = None, []
    n_demo = round(ws.demo_share * cfg.buffer.batch_size) if ws.source != "none" else 0
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(cfg.buffer.size), batch_size=cfg.buffer.batch_size - n_demo
    )
    if ws.source != "none":
        demos = demonstrations.prepare(cfg, run_dir)
        keys = demonstrations.transition_keys(demos)
        demo_buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(len(demos)))
        demo_buffer.extend(demos.select(*keys))
    prog = Progress(next_episode=[0] * cfg.collector.workers)
    if resume:
        state, folder = resume_state(run_dir, cfg.algo)
        loss.load_state_dict(state["model"])
        optim.load_state_dict(state["optim"])
        explorer.load_state_dict(state["explorer"])
        target_updater.load_state_dict(state["target_updater"])
        buffer.loads(folder / "buffer")
        prog = Progress(**state["progress"])
        set_rng_state(state["rng"])

    def save(worker: int, episode_index: list[int]) -> None:
        prog.next_episode = next_episodes(episode_index, worker)
        write_buffer()
        state = base_state(cfg, layout, prog) | {
            "model": loss.state_dict(),
            "optim": optim.state_dict(),
            "explorer": explorer.state_dict(),
            "target_updater": target_updater.state_dict(),
            "rng": rng_state(),
        }
        checkpoint.save_checkpoint(
            run_dir, state, frames=prog.frames, buffer=buffer, keep=cfg.logger.keep_checkpoints
        )

    def act(obs: TensorDict) -> TensorDict:
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            return policy(obs.clone())

    unwritten: list[Transition] = []  # written to the buffer in one extend before it is read

    def write_buffer() -> None:
        if unwritten:
            buffer.extend(stack_transitions(unwritten))
            unwritten.clear()

    def step(batch: TensorDict, n_demo: int) -> tuple[torch.Tensor, torch.Tensor]:
        """One gradient step: TD loss on ``batch``, plus the margin loss on its last
        ``n_demo`` rows (the demonstrations)."""
        total = loss(batch)["loss"]
        if n_demo:
            total = total + margin_loss(qnet, batch[-n_demo:], ws.margin)
        optim.zero_grad()
        total.backward()
        grad_norm = nn.utils.clip_grad_norm_(loss.parameters(), cfg.optim.max_grad_norm)
        optim.step()
        target_updater.step()
        return total, grad_norm

    def update() -> None:
        write_buffer()
        with clock.learning():
            if demo_buffer is None or n_demo == 0:
                total, grad_norm = step(buffer.sample(), 0)
            else:  # DQfD: a fixed share of each batch from the demonstrations
                own = buffer.sample().select(*keys)
                total, grad_norm = step(
                    torch.cat([own, demo_buffer.sample(n_demo).select(*keys)]), n_demo
                )
        prog.updates += 1
        if prog.updates % cfg.logger.log_every_updates == 0:
            log.update(prog.updates, prog.frames, loss=total.item(),
                       grad_norm=float(grad_norm), eps=float(explorer.eps))  # fmt: skip

    if demo_buffer is not None and not resume:  # DQfD's pre-training on the demonstrations alone
        for _ in range(ws.pretrain_steps):
            step(demo_buffer.sample(cfg.buffer.batch_size), cfg.buffer.batch_size)
        checkpoint.save_policy(
            run_dir / IMITATION,
            base_state(cfg, layout, prog) | {"model": qnet.state_dict(),
                                             "agreement": greedy_agreement(qnet, demos)},
        )  # fmt: skip

    log = open_log(cfg, run_dir, prog, resumed=resume)
    last_ckpt = start_frames = prog.frames
    try:
        with Workers(cfg, first_episodes=prog.next_episode) as workers:
            for i, obs in enumerate(workers.reset()):
                workers.send(i, act(obs))
            clock = Throughput()
            while prog.updates < updates_due(cfg, prog.frames):  # a resumed run's owed updates
                update()
            while not prog.done(cfg):
                for i, tr, metrics in workers.poll():
                    unwritten.append(tr)
                    clock.sim_s += float(tr["next", "elapsed_s"])
                    explorer.step(1)
                    prog.frames += 1
                    if metrics is not None:
                        log.episode(episode_row(metrics, worker=i, prog=prog))
                        prog.episodes += 1
                    tick(log, cfg, prog, episode_ended=metrics is not None)
                    if prog.done(cfg):
                        break
                    every = cfg.logger.checkpoint_every_frames
                    if metrics is not None and prog.frames - last_ckpt >= every:
                        save(i, workers.episode_index)
                        last_ckpt = prog.frames
                    workers.send(i, act(workers.obs[i]))  # the worker drives on while we learn
                    while prog.updates < updates_due(cfg, prog.frames):
                        update()
        clock.write(run_dir, prog, frames_at_start=start_frames)
    finally:
        log.close()
    return checkpoint.save_policy(
        run_dir / "policy.pt", base_state(cfg, layout, prog) | {"model": qnet.state_dict()}
    )


def load_actor(state: dict[str, Any]) -> QValueActor:
    """The trained Q-network of a checkpoint (its action: the best valid one)."""
    from agents.config import config_from_dict

    cfg = config_from_dict(state["config"])
    assert isinstance(cfg, DQNConfig)
    qnet = make_qnet(state["layout"], cfg)
    model = state["model"]
    if any(k.startswith("value_network_params") for k in model):  # a training checkpoint
        loss, _ = make_loss(qnet, cfg)
        loss.load_state_dict(model)
    else:
        qnet.load_state_dict(model)
    return qnet.eval()
