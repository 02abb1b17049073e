"""The vector env's adapters: Stable-Baselines3 and TorchRL train and roll out on it."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import coopsearch_env
from coopsearch_env.vector import vector_env

SMALL = {"n_agents": 3, "max_steps": 20, "action_mode": "control"}


# ---------------------------------------------------------------------------------- SB3
def test_sb3_slots_are_agents_of_sub_environments_with_terminal_observations():
    pytest.importorskip("stable_baselines3")
    from coopsearch_env.vector import sb3_vec_env

    venv = sb3_vec_env(2, **SMALL)
    assert venv.num_envs == 2 * SMALL["n_agents"]
    assert venv.seed(10) == [10, 10, 10, 11, 11, 11]
    obs = venv.reset()
    reference = vector_env(2, autoreset_mode="same_step", **SMALL)
    ref_obs, _ = reference.reset(seed=10)
    assert np.array_equal(obs, ref_obs.reshape(6, -1))
    rng = np.random.default_rng(0)
    returns = np.zeros(6)
    for step in range(SMALL["max_steps"]):
        actions = rng.uniform(-1, 1, size=(6, 2)).astype(np.float32)
        obs, rewards, dones, infos = venv.step(actions)
        ref_obs, ref_rewards, _, _, ref_infos = reference.step(actions.reshape(2, 3, 2))
        returns += rewards
        assert np.array_equal(obs, ref_obs.reshape(6, -1))
        assert np.array_equal(rewards, ref_rewards.reshape(-1))
        if step < SMALL["max_steps"] - 1:
            assert not dones.any() and infos == [{}] * 6
    assert dones.all()
    for slot, info in enumerate(infos):
        assert np.array_equal(
            info["terminal_observation"], ref_infos["final_obs"][slot // 3, slot % 3]
        )
        assert info["TimeLimit.truncated"] is True
        assert info["episode"]["l"] == SMALL["max_steps"]
        assert info["episode"]["r"] == pytest.approx(returns[slot], rel=1e-5)
        assert (
            info["metrics"]["mean_uncertainty"]
            == ref_infos["episode"]["mean_uncertainty"][slot // 3]
        )


def test_sb3_seeds_follow_the_vector_envs_rule_and_bad_ones_fail_at_once():
    pytest.importorskip("stable_baselines3")
    from coopsearch_env.seeding import MAX_SEED, SeedError
    from coopsearch_env.vector import sb3_vec_env

    venv = sb3_vec_env(2, **SMALL)
    # wrapping below 2**64, as vector_env(...).reset(seed=MAX_SEED) seeds its sub-environments
    assert venv.seed(MAX_SEED) == [MAX_SEED] * 3 + [0] * 3
    reference = vector_env(2, autoreset_mode="same_step", **SMALL)
    assert np.array_equal(venv.reset(), reference.reset(seed=MAX_SEED)[0].reshape(6, -1))
    for bad in (-1, MAX_SEED + 1, 2.5, True):
        with pytest.raises(SeedError, match="seed"):
            venv.seed(bad)  # type: ignore[arg-type]
        with pytest.raises(SeedError, match="seed"):
            sb3_vec_env(2, seed=bad, **SMALL)  # type: ignore[arg-type]


def test_sb3_ppo_trains_on_it_reproducibly_with_a_seed():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from coopsearch_env.vector import sb3_vec_env

    def train() -> np.ndarray:
        venv = sb3_vec_env(2, **SMALL)
        model = PPO("MlpPolicy", venv, seed=3, n_steps=32, batch_size=64, n_epochs=1, device="cpu")
        model.learn(400)  # a few hundred agent-steps: two rollouts, each ending episodes
        assert len(model.ep_info_buffer) > 0
        obs = venv.reset()
        return model.predict(obs, deterministic=True)[0]

    first, second = train(), train()
    assert first.shape == (6, 2)
    assert np.array_equal(first, second)


# ---------------------------------------------------------------------------------- TorchRL
@pytest.mark.parametrize("mode", ["control", "hybrid", "discrete"])
def test_torchrl_env_passes_check_env_specs_and_rolls_out_past_episode_ends(mode):
    pytest.importorskip("torchrl")
    from torchrl.envs.utils import check_env_specs

    from coopsearch_env.vector import torchrl_env

    env = torchrl_env(3, **{**SMALL, "action_mode": mode, "max_steps": 8})
    env.set_seed(0)
    check_env_specs(env)
    rollout = env.rollout(20, break_when_any_done=False)
    assert rollout.batch_size == (3, 20)
    assert rollout["next", "agents", "reward"].shape == (3, 20, 3, 1)
    done = rollout["next", "done"].squeeze(-1)
    assert done[:, 7].all() and done[:, 15].all() and done.sum() == 6
    # the infos travel: reward terms per agent and the episode summary on the last step
    terms = rollout["next", "agents", "info", "reward_uncertainty"]
    assert terms.shape == (3, 20, 3) and (terms > 0).any()
    summary = rollout["next", "episode", "mean_uncertainty"]
    assert not summary[:, 7].isnan().any() and summary[:, 6].isnan().all()


def test_torchrl_refuses_a_seed_the_other_entry_points_refuse():
    pytest.importorskip("torchrl")
    from coopsearch_env.seeding import MAX_SEED, SeedError
    from coopsearch_env.vector import torchrl_env

    env = torchrl_env(2, **SMALL)
    for bad in (-1, MAX_SEED + 1, 2**70):  # once wrapped silently to another seed
        with pytest.raises(SeedError, match=r"\[0, 2\*\*64 - 1\]"):
            env.set_seed(bad)


def test_torchrl_first_episode_is_the_parallel_env_with_seed_plus_index():
    pytest.importorskip("torchrl")
    import torch

    from coopsearch_env.vector import torchrl_env

    env = torchrl_env(2, **SMALL)
    env.set_seed(21)
    td = env.reset()
    actions = torch.zeros((2, 3, 2))
    td.set(("agents", "action"), actions)
    out = env.step(td)
    par = coopsearch_env.parallel_env(**SMALL)
    par.reset(seed=22)
    p_obs, p_rewards, *_ = par.step(dict.fromkeys(par.possible_agents, np.zeros(2, np.float32)))
    obs = out["next", "agents", "observation"][1].numpy()
    assert np.array_equal(obs, np.stack([p_obs[a] for a in par.possible_agents]))
    rewards = out["next", "agents", "reward"][1, :, 0].numpy()
    assert np.array_equal(
        rewards, np.array([p_rewards[a] for a in par.possible_agents], np.float32)
    )


# ---------------------------------------------------------------------------------- BenchMARL
@pytest.fixture(scope="module")
def benchmarl_integration() -> Any:
    pytest.importorskip("benchmarl")
    with warnings.catch_warnings():
        # torchrl 0.11 deprecates its own weight updaters, which BenchMARL 1.5 subclasses
        warnings.filterwarnings(
            "ignore", r"Creating .*WeightUpdater which inherits from", DeprecationWarning
        )
        from coopsearch_env.integrations import benchmarl as integration
    return integration


def test_benchmarl_get_from_yaml_loads_the_task_config_shipped_in_the_package(
    benchmarl_integration: Any,
) -> None:
    """BenchMARL's own route (``Task.get_from_yaml()``, as its examples and benchmarks use):
    the yaml ships inside this package, not in BenchMARL's install."""
    import yaml

    task_enum = benchmarl_integration.CoopSearchTask.COOPSEARCH
    path = benchmarl_integration.task_yaml(task_enum)
    package = Path(coopsearch_env.__file__).resolve().parent
    assert path.is_file() and path.resolve().is_relative_to(package)
    assert path.relative_to(benchmarl_integration.CONF_DIR).as_posix() == (
        "task/coopsearch/coopsearch.yaml"
    )
    shipped = yaml.safe_load(path.read_text(encoding="utf-8"))
    task = task_enum.get_from_yaml()
    assert isinstance(task, benchmarl_integration.CoopSearchTaskClass)
    assert task.name == "COOPSEARCH" and task.config == shipped
    assert task_enum.get_task() == task  # get_task() without a config reads the yaml too
    # the shipped values are the environment's defaults (the paper's setting)
    defaults = coopsearch_env.CoopSearchConfig()
    for key, value in shipped.items():
        if key != "num_threads":
            assert getattr(defaults, key) == value, key
    # and an env builds from it
    env = task.get_env_fun(2, True, 0, "cpu")()
    assert env.venv.config.n_agents == shipped["n_agents"] and env.venv.num_envs == 2
    env.close()


def test_benchmarl_get_from_yaml_with_a_path_and_bad_configs(
    benchmarl_integration: Any, tmp_path: Path
) -> None:
    task_enum = benchmarl_integration.CoopSearchTask.COOPSEARCH
    mine = tmp_path / "mine.yaml"
    mine.write_text("n_agents: 3\nmax_steps: 20\nsigma: 2.0\n", encoding="utf-8")
    task = task_enum.get_from_yaml(str(mine))
    assert task.config == {"n_agents": 3, "max_steps": 20, "sigma": 2.0}
    bad = tmp_path / "bad.yaml"
    bad.write_text("n_agents: 3\nn_agent: 4\n", encoding="utf-8")
    with pytest.raises(ValueError, match=r"bad\.yaml.*n_agent"):
        task_enum.get_from_yaml(str(bad))
    with pytest.raises(ValueError, match=r"sigma"):
        task_enum.get_task(config={"sigma": -1.0})
    with pytest.raises(ValueError, match=r"num_threads"):
        task_enum.get_task(config={"num_threads": 0})


def test_benchmarl_hydra_route_finds_the_task(benchmarl_integration: Any) -> None:
    """BenchMARL's command line (``benchmarl/run.py task=coopsearch/coopsearch``) composes the
    task from hydra's search path and looks the task up in its registry: both reach it."""
    from benchmarl.environments import task_config_registry
    from benchmarl.hydra_config import load_task_config_from_hydra
    from hydra import compose, initialize_config_module

    task_enum = benchmarl_integration.CoopSearchTask.COOPSEARCH
    assert task_config_registry["coopsearch/coopsearch"] is task_enum
    overrides = [
        "task=coopsearch/coopsearch",
        "algorithm=mappo",
        f"hydra.searchpath=[{benchmarl_integration.HYDRA_SEARCHPATH}]",
    ]
    with initialize_config_module("benchmarl.conf", version_base=None):
        cfg = compose("config", overrides=overrides)
    with pytest.warns(UserWarning, match="TaskConfig python dataclass not found"):
        task = load_task_config_from_hydra(cfg.task, "coopsearch/coopsearch")  # BenchMARL's
    assert task == task_enum.get_from_yaml()


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.filterwarnings("ignore::FutureWarning")
def test_benchmarl_runs_mappo_on_the_task_without_user_code(tmp_path):
    pytest.importorskip("benchmarl")
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig

    from coopsearch_env.integrations.benchmarl import CoopSearchTask

    task = CoopSearchTask.COOPSEARCH.get_task(config={"n_agents": 3, "max_steps": 20})
    config = ExperimentConfig.get_from_yaml()
    config.max_n_frames = 400
    config.on_policy_collected_frames_per_batch = 200
    config.on_policy_n_envs_per_worker = 10
    config.on_policy_n_minibatch_iters = 1
    config.on_policy_minibatch_size = 100
    config.evaluation = False
    config.loggers = []
    config.create_json = False
    config.checkpoint_at_end = False
    config.save_folder = str(tmp_path)
    config.sampling_device = config.train_device = config.buffer_device = "cpu"
    experiment = Experiment(
        task=task,
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=config,
    )
    experiment.run()
    assert experiment.total_frames == 400
    assert experiment.n_iters_performed == 2
    # the task reads the env's own layout: 3 agents, the state for the critic, the infos
    env = task.get_env_fun(2, True, 0, "cpu")()
    assert task.group_map(env) == {"agents": ["agent_0", "agent_1", "agent_2"]}
    assert task.state_spec(env)["state"].shape == (env.venv.state_dim,)
    assert "reward_uncertainty" in task.info_spec(env)["agents", "info"]
    rollout = env.rollout(20, break_when_any_done=False)
    logged = task.log_info(rollout)
    assert 0.0 < logged["coopsearch/mean_uncertainty"] < 1.0


def test_the_package_never_imports_the_learning_libraries_itself(tmp_path):
    import subprocess
    import sys

    code = (
        "import sys, coopsearch_env, coopsearch_env.vector, coopsearch_env.policies; "
        "heavy = [m for m in ('torch', 'stable_baselines3', 'torchrl', 'benchmarl') "
        "if m in sys.modules]; print(heavy); sys.exit(1 if heavy else 0)"
    )
    # from outside the checkout, whose source folder would shadow the installed package
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path
    )
    assert result.returncode == 0, result.stdout + result.stderr
