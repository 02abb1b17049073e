"""baselines/imitation.py: the actions read back from observations are the ones the core
applied, the demonstrations are IDC's, and cloning moves the actor onto them."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

BASELINES = Path(__file__).resolve().parents[1] / "baselines"
if str(BASELINES) not in sys.path:
    sys.path.insert(0, str(BASELINES))

import imitation  # noqa: E402
import ppo  # noqa: E402

from coopsearch_env.config import CoopSearchConfig  # noqa: E402
from coopsearch_env.vector import CoopSearchVectorEnv  # noqa: E402


@pytest.mark.parametrize("v_min", [0.0, -2.5, -5.0])
def test_applied_actions_invert_the_cores_control_map(v_min: float) -> None:
    config = CoopSearchConfig.from_kwargs(n_agents=3, action_mode="control", v_min=v_min)
    env = CoopSearchVectorEnv(4, autoreset_mode="same_step", copy=False, config=config)
    env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(20):
        actions = rng.uniform(-1.0, 1.0, size=(4, 3, 2))
        actions[0, 0] = (-1.0, 1.0)  # the ends of both ranges
        actions[1, 0] = (1.0, -1.0)
        obs, *_ = env.step(actions)
        back = imitation.applied_actions(obs.reshape(-1, env.obs_dim), config)
        np.testing.assert_allclose(back, actions.reshape(-1, 2), atol=2e-6)
    env.close()


def test_demonstrations_are_idcs_controls_and_leave_out_episode_ends() -> None:
    config = CoopSearchConfig.from_kwargs(n_agents=2, max_steps=30, action_mode="control")
    obs, actions = imitation.planner_demonstrations([config], 3, 2 * 3 * 40, seed=11)
    # 40 steps of 3 sub-environments of 2 agents, less the 3 x 2 rows of the step ending
    # each first episode (at step 30)
    assert obs.shape == (2 * 3 * 40 - 6, CoopSearchVectorEnv(1, config=config).obs_dim)
    assert actions.shape == (len(obs), 2) and np.all(np.abs(actions) <= 1.0 + 1e-6)
    # the first rows are the first observations of sub-environment 0, seeded 11, and their
    # actions are the controls IDC applied there
    hybrid = CoopSearchVectorEnv(
        1, autoreset_mode="same_step", copy=False, config=config.replace(action_mode="hybrid")
    )
    first = hybrid.reset(seed=11)[0].copy()  # copy=False: the next step overwrites it
    plan = np.zeros((1, 2, 3))
    plan[..., 2] = 1.0
    after, *_ = hybrid.step(plan)
    np.testing.assert_array_equal(obs[:2], first.reshape(2, -1))
    np.testing.assert_array_equal(actions[:2], imitation.applied_actions(after[0], config))
    assert np.any(actions[:, 0] > 0.5)  # IDC drives, it does not stand


def test_cloning_fits_the_actor_to_the_demonstrations() -> None:
    config = CoopSearchConfig.from_kwargs(n_agents=2, max_steps=40, action_mode="control")
    env = CoopSearchVectorEnv(2, autoreset_mode="same_step", copy=False, config=config)
    settings = ppo.PPOSettings(n_steps=10, batch_size=40, net=(32, 32), features="egocentric")
    model = ppo.LeanPPO(env, settings, seed=0)
    obs, actions = imitation.planner_demonstrations([config], 4, 4000, seed=3)
    before = model.net.critic.state_dict()
    std = model.net.log_std.detach().clone()
    losses = imitation.clone_actor(model, obs, actions, epochs=8, batch_size=256)
    assert len(losses) == 8 and losses[-1] < 0.6 * losses[0]
    with torch.no_grad():
        fitted = model.net.mean(model.inputs(obs, update=False)).numpy()
    assert np.mean((fitted - actions) ** 2) < losses[0]
    for name, value in model.net.critic.state_dict().items():  # the critic is PPO's
        assert torch.equal(value, before[name])
    assert torch.equal(model.net.log_std.detach(), std)
    with pytest.raises(ValueError, match="at least one minibatch of 256"):
        imitation.clone_actor(model, obs[:10], actions[:10], epochs=1, batch_size=256)
    env.close()
