"""The learners' targets on hand-built batches: masks, Double DQN, semi-MDP discounting."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from agents.actor_critic import make_actor_critic
from agents.actor_critic import make_loss as make_pg_loss
from agents.collect import STEPS_KEY, stack_transitions, transition
from agents.config import load_config
from agents.dqn import make_explorer, make_loss, make_qnet

N_ACTIONS = 8
OBS_DIM = 3
LAYOUT = {"obs_dim": OBS_DIM, "n_actions": N_ACTIONS}


def _dqn(algo: str, **over: object):
    cfg = load_config(algo, overrides=[f"{k}={v}" for k, v in over.items()])
    qnet = make_qnet(LAYOUT, cfg)
    loss, _ = make_loss(qnet, cfg)
    return cfg, qnet, loss


def _set_linear(params, bias: list[float]) -> None:
    """A linear Q-net (no hidden layer): weight 0, so Q(s, ·) = bias whatever s."""
    for key, value in params.items(include_nested=True, leaves_only=True):
        value.data.copy_(torch.tensor(bias) if key[-1] == "bias" else torch.zeros_like(value))


def _batch(
    next_mask: list[bool], *, elapsed: list[float], reward: float = 1.0, tau_s: float | None
) -> TensorDict:
    """Transitions built the way the workers build them (``agents.collect.transition``)."""
    rows = []
    for dt_s in elapsed:
        td = TensorDict(
            {
                "observation": torch.zeros(OBS_DIM),
                "action_mask": torch.ones(N_ACTIONS, dtype=torch.bool),
                "action": torch.tensor(0),
            },
            batch_size=[],
        )
        obs = {"observation": np.ones(OBS_DIM, np.float32), "action_mask": np.array(next_mask)}
        rows.append(transition(td, obs, reward, False, False, {"elapsed_s": dt_s}, tau_s=tau_s))
    return stack_transitions(rows)


def _target(loss, batch: TensorDict) -> torch.Tensor:
    """The loss's TD target, read from the squared TD error it writes (online Q(s, a) is 0)."""
    loss(batch)
    return batch["td_error"].squeeze(-1).sqrt()


def test_semi_mdp_target_is_r_plus_gamma_to_the_elapsed_time() -> None:
    _, qnet, loss = _dqn(
        "dqn", **{"loss.gamma": 0.9, "loss.loss_function": "l2", "model.hidden": "[]"}
    )
    _set_linear(loss.value_network_params, [0.0] * N_ACTIONS)
    # the target net's best action (7.0) is masked out at the next junction: the max is 3.0
    _set_linear(loss.target_value_network_params, [1, 5, 3, 2, 0, 0, 0, 7.0])
    mask = [True, False, True, True, True, True, True, False]
    batch = _batch(mask, elapsed=[30.0, 300.0], tau_s=60.0)
    assert batch[STEPS_KEY].squeeze(-1).tolist() == [0.5, 5.0]
    expected = 1.0 + 0.9 ** torch.tensor([0.5, 5.0]) * 3.0
    torch.testing.assert_close(_target(loss, batch), expected)
    # the switch off: γ per decision, whatever the elapsed time (the study's setting)
    plain = _batch(mask, elapsed=[30.0, 300.0], tau_s=None)
    assert STEPS_KEY not in plain
    torch.testing.assert_close(_target(loss, plain), torch.full((2,), 1.0 + 0.9 * 3.0))


def test_double_dqn_target_uses_the_online_argmax() -> None:
    over = {"loss.gamma": 0.5, "loss.loss_function": "l2", "model.hidden": "[]"}
    targets = {}
    for algo in ("dqn", "ddqn"):
        _, _, loss = _dqn(algo, **over)
        online = [0.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # online argmax: action 1
        _set_linear(loss.value_network_params, online)
        _set_linear(loss.target_value_network_params, [5.0, 1.0, 0, 0, 0, 0, 0, 0])
        batch = _batch([True] * N_ACTIONS, elapsed=[60.0], tau_s=None)
        targets[algo] = float(_target(loss, batch))
    assert targets["dqn"] == pytest.approx(1.0 + 0.5 * 5.0)  # max of the target net
    assert targets["ddqn"] == pytest.approx(1.0 + 0.5 * 1.0)  # target net at the online argmax


def test_gae_discounts_by_elapsed_time() -> None:
    cfg = load_config("ppo", overrides=["loss.gamma=0.9", "loss.gae_lambda=0.5"])
    net = make_actor_critic(LAYOUT, cfg.model)
    _, gae = make_pg_loss(net, cfg)
    critic = net.get_value_operator().module[1].module  # the value head
    torch.nn.init.zeros_(critic.weight)
    torch.nn.init.constant_(critic.bias, 2.0)  # V(s) = 2 for every state
    batch = _batch([True] * N_ACTIONS, elapsed=[30.0, 300.0], reward=1.0, tau_s=60.0)
    net.eval()
    with torch.no_grad():
        out = gae(batch)
    g0, g1 = 0.9**0.5, 0.9**5.0
    a1 = 1.0 + g1 * 2.0 - 2.0  # the last step bootstraps: r + γ^(Δt/τ)·V(s') − V(s)
    a0 = 1.0 + g0 * 2.0 - 2.0 + g0 * 0.5 * a1
    torch.testing.assert_close(out["advantage"].squeeze(-1), torch.tensor([a0, a1]))
    torch.testing.assert_close(out["value_target"][1, 0], torch.tensor(1.0 + g1 * 2.0))


masks = st.lists(st.booleans(), min_size=N_ACTIONS, max_size=N_ACTIONS).filter(any)


@pytest.fixture(scope="module")
def nets():
    cfg, qnet, _ = _dqn("dqn")
    _, _, loss = _dqn(
        "dqn", **{"loss.gamma": 0.9, "loss.loss_function": "l2", "model.hidden": "[]"}
    )
    actor = make_actor_critic(LAYOUT, load_config("ppo").model).eval().get_policy_operator()
    return qnet, make_explorer(qnet, cfg), actor, loss


@settings(max_examples=30, deadline=None)
@given(mask=masks, next_mask=masks, seed=st.integers(0, 2**16))
def test_masked_actions_are_valid_when_acting_and_in_the_target(
    nets, mask: list[bool], next_mask: list[bool], seed: int
) -> None:
    qnet, explorer, actor, loss = nets
    torch.manual_seed(seed)
    obs = TensorDict(
        {"observation": torch.randn(OBS_DIM), "action_mask": torch.tensor(mask)}, batch_size=[]
    )
    valid = set(np.flatnonzero(mask).tolist())
    assert int(qnet(obs.clone())["action"]) in valid
    with set_exploration_type(ExplorationType.RANDOM):  # ε = 1: every action a random one
        for _ in range(5):
            assert int(explorer(qnet(obs.clone()))["action"]) in valid
            assert int(actor(obs.clone())["action"]) in valid
    # the bootstrap: the target net's max over the next junction's valid actions only
    q_next = torch.randn(N_ACTIONS).abs() + 0.1
    _set_linear(loss.value_network_params, [0.0] * N_ACTIONS)
    _set_linear(loss.target_value_network_params, q_next.tolist())
    batch = _batch(next_mask, elapsed=[60.0], tau_s=None)
    expected = 1.0 + 0.9 * q_next[torch.tensor(next_mask)].max()
    torch.testing.assert_close(_target(loss, batch)[0], expected)
