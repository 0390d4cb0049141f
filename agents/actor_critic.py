"""PPO and A2C (TorchRL 0.14): one masked actor-critic, two losses.

Read top to bottom: the actor-critic (a shared trunk with LayerNorm and
dropout, a policy head whose logits are masked by ``MaskedCategorical`` so
exits a junction lacks are never drawn and the entropy counts valid actions
only, and a value head), the loss (``ClipPPOLoss``, ε 0.2, or ``A2CLoss``),
GAE (λ 0.95), then the loop: collect ``frames_per_batch`` decisions from the
workers, compute advantages per worker's trajectory, and update.

A2C is the synchronous form of A3C; the study's A3C had asynchronous workers,
which is what the free-running workers of ``agents.collect`` give: no worker
waits for another's decision.

Semi-MDP: with ``semi_mdp.enabled`` each transition carries
``steps_to_next_obs = elapsed_s / τ`` and GAE discounts by γ^(Δt/τ) (and
λ-weights per decision); off, γ per decision.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Categorical
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ActorValueOperator, MaskedCategorical, ProbabilisticActor, ValueOperator
from torchrl.objectives import A2CLoss, ClipPPOLoss
from torchrl.objectives.value import GAE

from agents import checkpoint, demonstrations
from agents.collect import Transition, Workers, saved_transition, stack_transitions
from agents.config import ActorCriticConfig, MLPSection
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


def _trunk(in_dim: int, model: MLPSection) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in model.hidden:
        layers.append(nn.Linear(in_dim, width))
        if model.layer_norm:
            layers.append(nn.LayerNorm(width))
        layers.append(nn.ReLU())
        if model.dropout > 0:
            layers.append(nn.Dropout(model.dropout))
        in_dim = width
    return nn.Sequential(*layers)


def make_actor_critic(layout: dict[str, Any], model: MLPSection) -> ActorValueOperator:
    """Shared trunk → (masked categorical policy over actions, state value)."""
    n = layout["n_actions"]
    width = model.hidden[-1]
    trunk = TensorDictModule(
        _trunk(layout["obs_dim"], model), in_keys=["observation"], out_keys=["hidden"]
    )
    actor = ProbabilisticActor(
        TensorDictModule(nn.Linear(width, n), in_keys=["hidden"], out_keys=["logits"]),
        in_keys={"logits": "logits", "mask": "action_mask"},
        distribution_class=MaskedCategorical,
        spec=Categorical(n),
        return_log_prob=True,
    )
    critic = ValueOperator(nn.Linear(width, 1), in_keys=["hidden"])
    return ActorValueOperator(trunk, actor, critic)


def make_loss(net: ActorValueOperator, cfg: ActorCriticConfig) -> tuple[nn.Module, GAE]:
    actor, critic = net.get_policy_operator(), net.get_value_operator()
    c = cfg.loss
    if cfg.algo == "ppo":
        loss: nn.Module = ClipPPOLoss(
            actor, critic, clip_epsilon=c.clip_epsilon, entropy_coeff=c.entropy_coef,
            critic_coeff=c.critic_coef, normalize_advantage=c.normalize_advantage,
        )  # fmt: skip
    else:
        loss = A2CLoss(actor, critic, entropy_coeff=c.entropy_coef, critic_coeff=c.critic_coef)
    gae = GAE(gamma=c.gamma, lmbda=c.gae_lambda, value_network=critic, average_gae=False)
    return loss, gae


IMITATION = "imitation.pt"
"""the policy right after behaviour cloning (the warm start's starting point)"""


def behaviour_cloning_loss(
    net: ActorValueOperator, batch: TensorDict, critic_coef: float
) -> torch.Tensor:
    """Cross-entropy of the masked policy on the demonstrator's actions, plus the critic
    fitted (smooth L1, as the RL losses' critic) to the demonstrations' discounted returns."""
    td = batch.select("observation", "action_mask").clone()
    with set_exploration_type(ExplorationType.RANDOM):
        td = net.get_policy_operator()(td)
    dist = MaskedCategorical(logits=td["logits"], mask=td["action_mask"])
    actor = -dist.log_prob(batch["action"].reshape(-1)).mean()
    value = net.get_value_operator()(td)["state_value"]
    critic = nn.functional.smooth_l1_loss(value, batch[demonstrations.RETURN_KEY])
    return actor + critic_coef * critic


def demo_agreement(net: ActorValueOperator, demos: TensorDict) -> float:
    """The share of demonstration states whose most probable action is the demonstrator's."""
    net.eval()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        acts = net.get_policy_operator()(demos.select("observation", "action_mask").clone())
    return float((acts["action"].reshape(-1) == demos["action"].reshape(-1)).float().mean())


def train(cfg: ActorCriticConfig, run_dir: str | Path, *, resume: bool = False) -> Path:
    """Train PPO or A2C into ``run_dir``; returns the final ``policy.pt``."""
    run_dir = Path(run_dir)
    seed_everything(cfg.seed)
    layout = probe_layout(cfg)
    net = make_actor_critic(layout, cfg.model)
    loss, gae = make_loss(net, cfg)
    optim = torch.optim.Adam(loss.parameters(), lr=cfg.optim.lr)
    policy = net.get_policy_operator()
    n_workers = cfg.collector.workers
    prog = Progress(next_episode=[0] * n_workers)
    batch: list[list[Transition]] = [[] for _ in range(n_workers)]  # per worker, in time order
    if resume:
        state, _ = resume_state(run_dir, cfg.algo)
        net.load_state_dict(state["model"])
        optim.load_state_dict(state["optim"])
        prog = Progress(**state["progress"])
        batch = [[saved_transition(t) for t in w] for w in state["batch"]]
        set_rng_state(state["rng"])

    def save(worker: int, episode_index: list[int]) -> None:
        prog.next_episode = next_episodes(episode_index, worker)
        state = base_state(cfg, layout, prog) | {
            "model": net.state_dict(),
            "optim": optim.state_dict(),
            "batch": [[dict(t) for t in w] for w in batch],
            "rng": rng_state(),
        }
        checkpoint.save_checkpoint(
            run_dir, state, frames=prog.frames, keep=cfg.logger.keep_checkpoints
        )

    def act(obs: TensorDict) -> TensorDict:
        net.eval()  # no dropout while acting
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            return policy(obs.clone())

    def update() -> None:
        with clock.learning():
            learn()
        for w in batch:
            w.clear()

    def learn() -> None:
        """Advantages per worker's trajectory, then epochs of minibatch steps."""
        net.eval()
        with torch.no_grad():
            data = torch.cat([gae(stack_transitions(w)) for w in batch if w])
        net.train()
        o = cfg.optim
        for _ in range(o.epochs):
            for idx in torch.randperm(len(data)).split(o.minibatch_size):
                out = loss(data[idx])
                total = sum((v for k, v in out.items() if k.startswith("loss_")), torch.zeros(()))
                optim.zero_grad()
                total.backward()
                grad_norm = nn.utils.clip_grad_norm_(loss.parameters(), o.max_grad_norm)
                optim.step()
                prog.updates += 1
                if prog.updates % cfg.logger.log_every_updates == 0:
                    scalars = {
                        k: v.item() for k, v in out.items() if k.startswith(("loss_", "entropy"))
                    }
                    log.update(prog.updates, prog.frames, grad_norm=float(grad_norm), **scalars)

    ws = cfg.warm_start
    if ws.source != "none" and not resume:  # behaviour cloning before RL
        demos = demonstrations.prepare(cfg, run_dir)
        net.train()
        for _ in range(ws.pretrain_steps):
            idx = torch.randint(len(demos), (cfg.optim.minibatch_size,))
            total = behaviour_cloning_loss(net, demos[idx], cfg.loss.critic_coef)
            optim.zero_grad()
            total.backward()
            nn.utils.clip_grad_norm_(loss.parameters(), cfg.optim.max_grad_norm)
            optim.step()
        checkpoint.save_policy(
            run_dir / IMITATION,
            base_state(cfg, layout, prog) | {"model": net.state_dict(),
                                             "agreement": demo_agreement(net, demos)},
        )  # fmt: skip

    log = open_log(cfg, run_dir, prog, resumed=resume)
    last_ckpt = start_frames = prog.frames
    try:
        with Workers(cfg, first_episodes=prog.next_episode) as workers:
            for i, obs in enumerate(workers.reset()):
                workers.send(i, act(obs))
            clock = Throughput()
            while not prog.done(cfg):
                for i, tr, metrics in workers.poll():
                    batch[i].append(tr)
                    clock.sim_s += float(tr["next", "elapsed_s"])
                    prog.frames += 1
                    if metrics is not None:
                        log.episode(episode_row(metrics, worker=i, prog=prog))
                        prog.episodes += 1
                    tick(log, cfg, prog, episode_ended=metrics is not None)
                    if prog.done(cfg):
                        break
                    if sum(map(len, batch)) >= cfg.optim.frames_per_batch:
                        update()  # on-policy: the waiting workers get their next action after it
                    every = cfg.logger.checkpoint_every_frames
                    if metrics is not None and prog.frames - last_ckpt >= every:
                        save(i, workers.episode_index)
                        last_ckpt = prog.frames
                    workers.send(i, act(workers.obs[i]))
        clock.write(run_dir, prog, frames_at_start=start_frames)
    finally:
        log.close()
    return checkpoint.save_policy(
        run_dir / "policy.pt", base_state(cfg, layout, prog) | {"model": net.state_dict()}
    )


def load_actor(state: dict[str, Any]) -> TensorDictModule:
    """The trained policy of a checkpoint, in eval mode (no dropout); it draws valid actions."""
    from agents.config import config_from_dict

    cfg = config_from_dict(state["config"])
    assert isinstance(cfg, ActorCriticConfig)
    net = make_actor_critic(state["layout"], cfg.model)
    net.load_state_dict(state["model"])
    return net.get_policy_operator().eval()
