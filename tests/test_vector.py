"""The batched vector env against the ParallelEnv it batches: bit-identical episodes, autoreset
modes, thread-count independence, infos, and bad input."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import coopsearch_env
from coopsearch_env import _core
from coopsearch_env.vector import INFO_EVENTS, INFO_TERMS, CoopSearchVectorEnv, vector_env

SMALL = {"n_agents": 3, "max_steps": 12, "sensor_radius": 25.0}


def _parallel_envs(num: int, seed: int, **config):
    envs = [coopsearch_env.parallel_env(**config) for _ in range(num)]
    observations = [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]
    return envs, observations


def _stack(env, per_agent):
    return np.stack([per_agent[a] for a in env.possible_agents])


def _random_actions(venv: CoopSearchVectorEnv, rng: np.random.Generator, plan_share: float = 0.3):
    e, n = venv.num_envs, venv.n_agents
    mode = venv.config.action_mode
    if mode == "discrete":
        return rng.integers(0, venv.single_action_space.n, size=(e, n))
    width = venv.single_action_space.shape[0]
    actions = rng.uniform(-1, 1, size=(e, n, width)).astype(np.float32)
    if mode == "hybrid":
        actions[..., 2] = np.where(rng.random((e, n)) < plan_share, 0.5, -0.5)
    return actions


@pytest.mark.parametrize("mode", ["control", "hybrid", "discrete"])
def test_each_sub_environment_is_the_parallel_env_with_seed_plus_index(mode):
    venv = vector_env(3, action_mode=mode, **SMALL)
    obs, _ = venv.reset(seed=40)
    envs, first = _parallel_envs(3, 40, action_mode=mode, **SMALL)
    for i, env in enumerate(envs):
        assert np.array_equal(obs[i], _stack(env, first[i]))
    rng = np.random.default_rng(1)
    for _ in range(SMALL["max_steps"]):
        actions = _random_actions(venv, rng)
        obs, rewards, terminated, truncated, infos = venv.step(actions)
        for i, env in enumerate(envs):
            step = env.step({a: actions[i, j] for j, a in enumerate(env.possible_agents)})
            p_obs, p_rewards, p_term, p_trunc, p_infos = step
            assert np.array_equal(obs[i], _stack(env, p_obs))
            expected = np.array([p_rewards[a] for a in env.possible_agents], dtype=np.float32)
            assert np.array_equal(rewards[i], expected)
            assert list(terminated[i]) == [p_term[a] for a in env.possible_agents]
            assert list(truncated[i]) == [p_trunc[a] for a in env.possible_agents]
            for j, a in enumerate(env.possible_agents):
                assert infos["used_planner"][i, j] == p_infos[a]["used_planner"]
                assert infos["agent_collisions"][i, j] == p_infos[a]["agent_collisions"]
                assert infos["detected_targets"][i, j] == len(p_infos[a]["detected_targets"])
                for name in INFO_TERMS:
                    assert infos[name][i, j] == np.float32(p_infos[a][name])
            # the whole core state, not only what the step returned
            assert venv.core.env_bytes(i) == env.core.to_bytes()
    # the last step ended every episode: its summary is the ParallelEnv's
    assert infos["_episode"].all()
    for i, env in enumerate(envs):
        summary = env.core.metrics()
        for name, values in infos["episode"].items():
            assert values[i] == summary[name] or (np.isnan(values[i]) and np.isnan(summary[name]))


def test_the_info_terms_are_the_cores_and_the_parallel_envs():
    """INFO_TERMS are the core's reward-term names (``sim/task.rs``), each the config field that
    weights it; the ParallelEnv writes the same terms under the same keys, in the same order."""
    assert tuple(_core.reward_terms()) == INFO_TERMS
    assert set(INFO_TERMS) <= {f.name for f in dataclasses.fields(coopsearch_env.CoopSearchConfig)}
    env = coopsearch_env.parallel_env(**SMALL)
    env.reset(seed=2)
    *_, infos = env.step({a: np.array([1.0, 0.3, -1.0], np.float32) for a in env.agents})
    for info in infos.values():
        terms = [k for k in info if k not in (*INFO_EVENTS, "used_planner")]
        assert terms == list(INFO_TERMS)


def _rollout(num_threads: int, mode: str = "hybrid", steps: int = 30):
    venv = vector_env(
        5, num_threads=num_threads, action_mode=mode, autoreset_mode="same_step", **SMALL
    )
    obs, _ = venv.reset(seed=7)
    rng = np.random.default_rng(3)
    history = [obs]
    for _ in range(steps):
        obs, rewards, _, _, infos = venv.step(_random_actions(venv, rng, plan_share=0.6))
        history += [obs, rewards, infos["final_obs"], infos["used_planner"]]
    return history, [venv.core.env_bytes(i) for i in range(venv.num_envs)]


def test_results_do_not_depend_on_the_number_of_threads():
    one, bytes_one = _rollout(1)
    for threads in (2, 4):
        other, bytes_other = _rollout(threads)
        assert bytes_other == bytes_one
        assert all(np.array_equal(a, b) for a, b in zip(one, other))


def test_same_step_autoreset_returns_the_next_episode_and_keeps_the_last_observation():
    venv = vector_env(2, autoreset_mode="same_step", action_mode="control", **SMALL)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    venv.reset(seed=100)
    envs, _ = _parallel_envs(2, 100, action_mode="control", **SMALL)
    actions = np.zeros((2, SMALL["n_agents"], 2), dtype=np.float32)
    for step in range(SMALL["max_steps"]):
        obs, _, _, truncated, infos = venv.step(actions)
        last = [env.step(dict.fromkeys(env.possible_agents, actions[0, 0])) for env in envs]
        if step < SMALL["max_steps"] - 1:
            assert not infos["_final_obs"].any()
    assert truncated.all() and infos["_final_obs"].all()
    for i, env in enumerate(envs):
        assert np.array_equal(infos["final_obs"][i], _stack(env, last[i][0]))
        # the new episode is the ParallelEnv reset with the documented next seed
        next_seed = _core.VectorSimulator.episode_seed(100 + i, 1)
        fresh = env.reset(seed=next_seed)[0]
        assert np.array_equal(obs[i], _stack(env, fresh))
    assert list(venv.core.episode_indices()) == [1, 1]


def test_next_step_autoreset_resets_on_the_following_step_with_zero_reward():
    venv = vector_env(2, action_mode="control", **SMALL)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    venv.reset(seed=3)
    actions = np.full((2, SMALL["n_agents"], 2), 0.5, dtype=np.float32)
    for _ in range(SMALL["max_steps"]):
        _, _, _, truncated, _ = venv.step(actions)
    assert truncated.all()
    obs, rewards, terminated, truncated, infos = venv.step(actions)
    assert not (terminated.any() or truncated.any() or infos["_episode"].any())
    assert (rewards == 0).all()
    env = coopsearch_env.parallel_env(action_mode="control", **SMALL)
    fresh = env.reset(seed=_core.VectorSimulator.episode_seed(4, 1))[0]
    assert np.array_equal(obs[1], _stack(env, fresh))


def test_disabled_autoreset_refuses_to_step_an_ended_episode_until_a_masked_reset():
    venv = vector_env(2, autoreset_mode="disabled", action_mode="control", **SMALL)
    obs, _ = venv.reset(seed=0)
    actions = np.zeros((2, SMALL["n_agents"], 2), dtype=np.float32)
    for _ in range(SMALL["max_steps"]):
        obs, *_ = venv.step(actions)
    before = [venv.core.env_bytes(i) for i in range(2)]
    with pytest.raises(RuntimeError, match="sub-environment 0 has ended"):
        venv.step(actions)
    assert [venv.core.env_bytes(i) for i in range(2)] == before
    new_obs, _ = venv.reset(options={"reset_mask": np.array([True, False])})
    assert np.array_equal(new_obs[1], obs[1])  # the other row keeps its last observation
    assert not np.array_equal(new_obs[0], obs[0])
    with pytest.raises(RuntimeError, match="sub-environment 1 has ended"):
        venv.step(actions)


def test_infos_have_the_same_keys_and_shapes_at_reset_and_step():
    venv = vector_env(4, autoreset_mode="same_step", **SMALL)
    _, reset_infos = venv.reset(seed=1)
    _, _, _, _, step_infos = venv.step(np.zeros((4, 3, 3), dtype=np.float32))
    assert reset_infos.keys() == step_infos.keys()
    for key, value in reset_infos.items():
        if isinstance(value, dict):
            assert value.keys() == step_infos[key].keys()
            continue
        assert value.shape == step_infos[key].shape and value.dtype == step_infos[key].dtype
    assert step_infos["reward_uncertainty"].shape == (4, 3)


def test_spaces_describe_the_arrays():
    venv = vector_env(4, **SMALL)
    obs, _ = venv.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (4, 3, venv.obs_dim)
    assert venv.observation_space.shape == obs.shape and venv.observation_space.contains(obs)
    assert venv.single_observation_space.shape == (venv.obs_dim,)
    assert venv.action_space.shape == (4, 3, 3) and venv.single_action_space.shape == (3,)
    state = venv.state()
    assert state.shape == (4, venv.state_dim) and venv.state_space.contains(state)
    env = coopsearch_env.parallel_env(**SMALL)
    env.reset(seed=2)
    assert np.array_equal(state[2], env.state())
    discrete = vector_env(2, action_mode="discrete", **SMALL)
    assert discrete.action_space.shape == (2, 3)


@pytest.mark.parametrize(
    ("mode", "spec"),
    [("hybrid", ("box", 3)), ("control", ("box", 2)), ("discrete", ("discrete", 12))],
)
def test_the_action_space_is_the_one_the_core_decodes(mode, spec):
    # the vector env asks the core for its action space (no Python codec): the space is the
    # ParallelEnv's, and every action sampled from it is accepted by the core
    venv = vector_env(2, action_mode=mode, **SMALL)
    assert venv._sim.action_space_spec == spec
    env = coopsearch_env.parallel_env(action_mode=mode, **SMALL)
    assert venv.single_action_space == env.action_space(env.possible_agents[0])
    venv.reset(seed=0)
    venv.action_space.seed(1)
    for _ in range(3):
        venv.step(venv.action_space.sample())


def test_copy_false_reuses_its_buffers_and_copy_true_does_not():
    reused = vector_env(2, copy=False, **SMALL)
    a, _ = reused.reset(seed=0)
    b, *_ = reused.step(np.zeros((2, 3, 3), dtype=np.float32))
    assert a is b
    fresh = vector_env(2, **SMALL)
    c, _ = fresh.reset(seed=0)
    d, *_ = fresh.step(np.zeros((2, 3, 3), dtype=np.float32))
    assert c is not d and not np.shares_memory(c, d)
    assert np.array_equal(b, d)


@pytest.mark.parametrize(
    ("mode", "bad", "message"),
    [
        ("control", np.zeros((2, 3, 3)), r"shape \(2, 3, 2\)"),
        ("control", np.zeros((2, 3, 2), dtype=bool), "dtype bool"),
        ("control", "left", "shape"),
        ("discrete", np.zeros((2, 3), dtype=np.float32), "integers"),
    ],
)
def test_malformed_actions_are_refused_and_change_nothing(mode, bad, message):
    venv = vector_env(2, action_mode=mode, **SMALL)
    venv.reset(seed=0)
    before = [venv.core.env_bytes(i) for i in range(2)]
    with pytest.raises(ValueError, match=message):
        venv.step(bad)
    assert [venv.core.env_bytes(i) for i in range(2)] == before


@pytest.mark.parametrize(
    ("mode", "value", "message"),
    [
        ("control", np.nan, "not finite"),
        ("control", 1.5, "out of range"),
        ("hybrid", -np.inf, "not finite"),
        ("control", np.float64(-(2.0**63)), "out of range"),
        ("discrete", 12, "out of range"),
        ("discrete", -1, "out of range"),
    ],
)
def test_bad_values_name_the_sub_environment_and_agent(mode, value, message):
    venv = vector_env(3, action_mode=mode, **SMALL)
    venv.reset(seed=0)
    before = [venv.core.env_bytes(i) for i in range(3)]
    if mode == "discrete":
        actions = np.zeros((3, 3), dtype=np.int64)
        actions[2, 1] = value
    else:
        actions = np.zeros((3, 3, venv.single_action_space.shape[0]))
        actions[2, 1, 0] = value
    with pytest.raises(ValueError, match=rf"sub-environment 2, agent_1: action is {message}"):
        venv.step(actions)
    assert [venv.core.env_bytes(i) for i in range(3)] == before


def test_huge_unsigned_discrete_actions_are_out_of_range_even_with_clip_actions():
    actions = np.array([[0, 0, 2**64 - 1]], dtype=np.uint64)
    for clip in (False, True):  # clipping is for Box actions, never for an index
        venv = vector_env(1, action_mode="discrete", clip_actions=clip, **SMALL)
        venv.reset(seed=0)
        with pytest.raises(ValueError, match="agent_2: action is out of range"):
            venv.step(actions)


def test_calls_before_reset_and_bad_constructor_arguments():
    venv = vector_env(2, **SMALL)
    with pytest.raises(RuntimeError, match="before reset"):
        venv.step(np.zeros((2, 3, 3), dtype=np.float32))
    with pytest.raises(RuntimeError, match="before reset"):
        venv.state()
    for kwargs, message in [
        ({"num_envs": 0}, "num_envs"),
        ({"num_envs": 2, "num_threads": 0}, "num_threads"),
        ({"num_envs": 2, "autoreset_mode": "sometimes"}, "autoreset_mode"),
        ({"num_envs": 2, "render_mode": "human"}, "render_mode"),
        ({"num_envs": 2, "n_agent": 3}, "unknown config field"),
    ]:
        with pytest.raises(ValueError, match=message):
            CoopSearchVectorEnv(**kwargs)
    with pytest.raises(ValueError, match="2 seeds"):
        venv.reset(seed=[1, 2, 3])


def test_seed_lists_and_unseeded_resets_are_reproducible():
    venv = vector_env(2, **SMALL)
    listed, _ = venv.reset(seed=[9, 4])
    env = coopsearch_env.parallel_env(**SMALL)
    assert np.array_equal(listed[1], _stack(env, env.reset(seed=4)[0]))
    venv.reset(seed=5)
    after_seed, _ = venv.reset()
    venv.reset(seed=5)
    again, _ = venv.reset()
    assert np.array_equal(after_seed, again)


def test_a_concurrent_call_is_refused_not_mixed():
    venv = vector_env(2, **SMALL)
    venv.reset(seed=0)
    with venv._exclusive("step()"), pytest.raises(RuntimeError, match="another thread"):
        venv.step(np.zeros((2, 3, 3), dtype=np.float32))
    errors: list[BaseException] = []

    def work():
        try:
            venv.step(np.zeros((2, 3, 3), dtype=np.float32))
        except RuntimeError as exc:
            errors.append(exc)

    with venv._exclusive("step()"):
        thread = threading.Thread(target=work)
        thread.start()
        thread.join()
    assert len(errors) == 1 and "another thread" in str(errors[0])
