"""The learners' experience through the real collector and training loops, on real SUMO.

``test_agents_targets`` checks the targets on batches built by hand with
``transition()``; these check what the training loops themselves hand on: the
transitions a DQN run stores in its replay buffer (read back from the run's
checkpoint) and the trajectories a PPO run gives its GAE (seen by a forward hook
on the estimator, which runs unchanged). The crossroads city without traffic
drives a whole EVENING shift in about 250 decisions, so a tiny budget reaches
the shift's end, where the bootstrap must use the shift's last observation and
not the next shift's first (the worker has already reset).
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from testkit import crossroads_scenario
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.objectives.value import GAE

from agents import actor_critic, checkpoint, dqn
from agents.collect import STEPS_KEY, Workers, env_settings, stack_transitions
from agents.config import TrainConfig, load_config
from agents.episodes import TrainingEnvFactory

TAU_S = 60.0
PROGRESS = -1  # the local observation ends with the shift's progress: ~0 at reset, 1 at its end


@pytest.fixture(scope="module")
def crossroads(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return crossroads_scenario(tmp_path_factory.mktemp("collect") / "x")


@pytest.fixture(autouse=True)
def _torch_state():
    """Training sets torch's seed and one thread for the whole process: put them back."""
    threads, rng = torch.get_num_threads(), torch.get_rng_state()
    yield
    torch.set_num_threads(threads)
    torch.set_rng_state(rng)


def _config(algo: str, scenario: Path, *sets: str) -> TrainConfig:
    return load_config(algo, overrides=[
        f"env.scenario={scenario}", "env.traffic=none", "env.incidents=none",
        "env.holdout_days=1", f"semi_mdp.tau_s={TAU_S}", "logger.tensorboard=false",
        "logger.progress=false", *sets,
    ])  # fmt: skip


def _replay_in_process(cfg: TrainConfig, transitions: TensorDict) -> None:
    """Drive worker 0's env in this process with the stored actions: each stored
    transition must be that step (next observation, reward, flags, elapsed time), the
    one that ends a shift must carry its last observation, and the next one must start
    from the reset."""
    env = TrainingEnvFactory(cfg.env.scenario, env_settings(cfg), cfg.seed, 0, 0)()
    try:
        obs, _ = env.reset()
        ends = 0
        for k in range(len(transitions)):
            tr = transitions[k]
            want = torch.as_tensor(obs["observation"], dtype=torch.float32)
            torch.testing.assert_close(tr["observation"], want, rtol=0, atol=0)
            obs, reward, terminated, truncated, info = env.step(int(tr["action"]))
            nxt = tr["next"]
            got_next = torch.as_tensor(obs["observation"], dtype=torch.float32)
            torch.testing.assert_close(nxt["observation"], got_next, rtol=0, atol=0)
            assert float(nxt["reward"]) == pytest.approx(reward, rel=1e-6, abs=1e-6)
            assert (bool(nxt["terminated"]), bool(nxt["truncated"])) == (terminated, truncated)
            assert bool(nxt["done"]) == (terminated or truncated)
            assert float(nxt["elapsed_s"]) == info["elapsed_s"] > 0
            if terminated or truncated:
                ends += 1
                assert truncated and float(nxt["observation"][PROGRESS]) == 1.0
                obs, _ = env.reset()  # what the worker did; the next transition starts here
                assert float(obs["observation"][PROGRESS]) < 0.01
        assert ends >= 1, "no shift ended within the stored transitions"
    finally:
        env.close()


def _steps_check(transitions: TensorDict, *, semi_mdp: bool) -> None:
    elapsed = transitions["next", "elapsed_s"]
    if semi_mdp:
        torch.testing.assert_close(transitions[STEPS_KEY], elapsed / TAU_S)
    else:  # γ once per decision: no key (TorchRL's Δ = 1), or a key of ones
        assert STEPS_KEY not in transitions or bool((transitions[STEPS_KEY] == 1).all())


@pytest.mark.timeout(300)
def test_dqn_replay_buffer_holds_the_env_steps_with_their_discount_power(
    crossroads: Path, tmp_path: Path
) -> None:
    """The replay buffer of a real run (its first checkpoint, written at the first shift's
    end) holds exactly worker 0's steps, with ``steps_to_next_obs = elapsed_s / τ``, and
    the shift's end with its last observation."""
    cfg = _config("dqn", crossroads, "semi_mdp.enabled=true", "collector.total_frames=320",
                  "buffer.learning_starts=64", "logger.checkpoint_every_frames=1",
                  "logger.keep_checkpoints=10")  # fmt: skip
    dqn.train(cfg, tmp_path / "run")
    first = sorted((tmp_path / "run" / "checkpoints").glob("frames-*"))[0]
    assert checkpoint.load(first / "state.pt")["progress"]["episodes"] == 1
    assert isinstance(cfg, dqn.DQNConfig)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.buffer.size))
    buffer.loads(first / "buffer")
    stored = buffer[: len(buffer)]
    assert bool(stored["next", "done"][-1]), "the checkpoint at a shift's end holds that end"
    _steps_check(stored, semi_mdp=True)
    elapsed = stored["next", "elapsed_s"]
    assert elapsed.min() < 30.0 and elapsed.max() >= 300.0  # blocks and dwells: Δ varies
    _replay_in_process(cfg, stored)


@pytest.mark.timeout(120)
def test_without_semi_mdp_the_workers_transitions_discount_once_per_decision(
    crossroads: Path,
) -> None:
    """Semi-MDP off (the study's setting): the collector's transitions carry no Δ."""
    cfg = _config("dqn", crossroads, "semi_mdp.enabled=false")
    got = []
    with Workers(cfg) as workers:
        obs = workers.reset()[0]
        for _ in range(3):
            valid = int(obs["action_mask"].nonzero()[0])
            workers.send(0, obs.update({"action": torch.tensor(valid)}))
            ((_, tr, _),) = workers.poll(timeout=60)
            got.append(tr)
            obs = workers.obs[0]
    assert len(got) == 3
    stored = stack_transitions(got)
    assert bool((stored["next", "elapsed_s"] > 0).all())
    _steps_check(stored, semi_mdp=False)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("algo", ["ppo", pytest.param("a2c", marks=pytest.mark.slow)])
def test_gae_sees_each_workers_trajectory_and_discounts_by_elapsed_time(
    crossroads: Path, tmp_path: Path, algo: str
) -> None:
    """What a real PPO (A2C) run hands its GAE: one worker's consecutive steps per call,
    the shift's end bootstrapped from its last observation, and advantages discounted by
    γ^(elapsed_s / τ), which per-decision γ would not give."""
    cfg = _config(algo, crossroads, "semi_mdp.enabled=true", "collector.workers=2",
                  "collector.total_frames=800", "optim.frames_per_batch=64",
                  "optim.epochs=1", "optim.minibatch_size=64")  # fmt: skip
    assert isinstance(cfg, actor_critic.ActorCriticConfig)
    gamma, lmbda = cfg.loss.gamma, cfg.loss.gae_lambda
    seen: list[TensorDict] = []

    def record(module: torch.nn.Module, args: tuple, out: object) -> None:
        if isinstance(module, GAE):
            seen.append(out.clone())  # type: ignore[attr-defined]

    hook = torch.nn.modules.module.register_module_forward_hook(record)
    try:
        actor_critic.train(cfg, tmp_path / "run")
    finally:
        hook.remove()
    assert len(seen) >= 11  # 800 decisions, an update every 64, one GAE call per worker
    ends = 0
    for traj in seen:
        nxt = traj["next"]
        done = nxt["done"].squeeze(-1)
        # one worker in time order: each step starts where the last one ended, but after a
        # shift's end, where the reset's first observation follows the last one
        follows = torch.isclose(nxt["observation"][:-1], traj["observation"][1:]).all(-1)
        assert torch.equal(follows, ~done[:-1])
        for k in done.nonzero().ravel().tolist():
            ends += 1
            assert float(nxt["observation"][k, PROGRESS]) == 1.0  # the bootstrap's input
            if k + 1 < len(traj):
                assert float(traj["observation"][k + 1, PROGRESS]) < 0.01
        _steps_check(traj, semi_mdp=True)
        # GAE by hand from the values it computed: δ = r + γ^Δ V(s') (1 − term) − V(s)
        r, v = nxt["reward"].squeeze(-1), traj["state_value"].squeeze(-1)
        v_next = nxt["state_value"].squeeze(-1)
        term = nxt["terminated"].squeeze(-1).float()
        for power, must_match in ((traj[STEPS_KEY].squeeze(-1), True), (1.0, False)):
            g = gamma**power * torch.ones_like(r)
            delta = r + g * v_next * (1 - term) - v
            adv = torch.zeros_like(r)
            running = torch.tensor(0.0)
            for t in reversed(range(len(r))):
                running = delta[t] + g[t] * lmbda * (1 - done[t].float()) * running
                adv[t] = running
            close = torch.allclose(traj["advantage"].squeeze(-1), adv, rtol=1e-4, atol=1e-5)
            assert close == must_match, "γ^Δ" if must_match else "per-decision γ fits as well"
    assert ends >= 1
