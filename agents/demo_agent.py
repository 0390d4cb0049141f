"""A short Double DQN run for the end-to-end demo (`make run`): trained, plotted, ready to drive."""

from __future__ import annotations

from pathlib import Path

from agents.config import load_config
from agents.evaluate import LearnedPolicy
from agents.results import learning_curves
from agents.train import train

DEMO_SHIFTS = 20


def train_demo_agent(
    scenario: str | Path, run_dir: str | Path, *, shifts: int = DEMO_SHIFTS, seed: int = 0
) -> tuple[LearnedPolicy, Path]:
    """Double DQN for ``shifts`` training shifts on empty roads; (the agent, its learning curve PNG).

    A budget this small shows the pipeline, not a trained patrol: docs/agents.md has
    the budgets and results that compare learners with heuristics.
    """
    run_dir = Path(run_dir)
    cfg = load_config("ddqn", overrides=[f"collector.total_shifts={shifts}", f"seed={seed}",
                                         "env.traffic=none"])  # fmt: skip
    cfg.env.scenario = str(Path(scenario).resolve())
    train(cfg, run_dir)
    curve = learning_curves([run_dir], run_dir / "learning_curve.png", window=2)
    return LearnedPolicy(run_dir, name="ddqn"), curve
