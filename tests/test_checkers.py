"""The ecosystem's own checkers, run on a matrix of configurations (see conftest).

Every env a checker makes is watched (:class:`PlannerUse`): its action spaces are seeded, so
that the checker's samples are reproducible, and the agent-steps on and off the IDC planner
are counted from the infos, so that each test also shows that the checker drove agents on the
planner in the modes that have it (and never in ``"control"`` mode).
"""

from __future__ import annotations

import re
import sys
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

import gymnasium
import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
)
from pettingzoo.utils.conversions import parallel_to_aec

import coopsearch_env
from coopsearch_env import coopsearch_v0

#: Episode length for the checkers (the configurations come from conftest.CHECKER_CONFIGS).
CHECKER_MAX_STEPS = 12
#: Seed of the action spaces of every watched env (agent i: SPACE_SEED + i).
SPACE_SEED = 2024


def short(config: dict[str, Any]) -> dict[str, Any]:
    return {"max_steps": CHECKER_MAX_STEPS, **config}


class PlannerUse:
    """Seeds the action spaces of the envs it watches and counts their agent-steps on and off
    the IDC planner (``infos[agent]["used_planner"]`` of every step)."""

    def __init__(self) -> None:
        self.on = 0
        self.off = 0
        self.envs = 0

    def watch(self, env: Any) -> Any:
        par = env.unwrapped
        assert isinstance(par, coopsearch_env.CoopSearchParallelEnv)
        step = par.step

        def counted(actions: dict[str, Any]) -> Any:
            result = step(actions)
            for info in result[4].values():
                assert type(info["used_planner"]) is bool
                if info["used_planner"]:
                    self.on += 1
                else:
                    self.off += 1
            return result

        # the AEC conversion calls the parallel env's step as well: patch the instance
        par.step = counted  # type: ignore[method-assign]
        for i, agent in enumerate(par.possible_agents):
            par.action_space(agent).seed(SPACE_SEED + i)
        self.envs += 1
        return env

    def factory(self, make: Callable[..., Any], **config: Any) -> Callable[..., Any]:
        """``make(**config, **kwargs)``, watched."""

        def made(**kwargs: Any) -> Any:
            return self.watch(make(**{**config, **kwargs}))

        return made

    def check(self, config: dict[str, Any]) -> None:
        """The checker stepped; on the planner exactly in the modes that have one."""
        assert self.envs > 0 and self.on + self.off > 0, "the checker never stepped"
        if config.get("action_mode", "hybrid") == "control":
            assert self.on == 0, f"{self.on} agent-steps on the planner in control mode"
        else:
            assert self.on > 0, f"the checker never put an agent on the planner ({self.off})"
            assert self.off > 0, f"the checker always put the agents on the planner ({self.on})"


def test_parallel_api(checker_config: dict[str, Any]) -> None:
    use = PlannerUse()
    env = use.watch(coopsearch_env.parallel_env(**short(checker_config)))
    parallel_api_test(env, num_cycles=3 * CHECKER_MAX_STEPS)
    env.close()
    use.check(checker_config)


def test_aec_api(checker_config: dict[str, Any]) -> None:
    use = PlannerUse()
    env = parallel_to_aec(use.watch(coopsearch_env.parallel_env(**short(checker_config))))
    api_test(env, num_cycles=3 * CHECKER_MAX_STEPS)
    env.close()
    use.check(checker_config)


def test_aec_api_of_the_module_env(checker_config: dict[str, Any]) -> None:
    use = PlannerUse()
    env = use.watch(coopsearch_v0.env(**short(checker_config)))
    api_test(env, num_cycles=3 * CHECKER_MAX_STEPS)
    use.check(checker_config)


def test_parallel_seed(checker_config: dict[str, Any]) -> None:
    use = PlannerUse()
    parallel_seed_test(use.factory(coopsearch_env.parallel_env, **short(checker_config)))
    assert use.envs == 2 and use.on + use.off > 0
    # pettingzoo 1.27's parallel seed test stops after the first step (it breaks on
    # `any(terminations)` of a non-empty dict); test_aec_seed and test_determinism.py compare
    # whole episodes


def test_aec_seed(checker_config: dict[str, Any]) -> None:
    use = PlannerUse()
    seed_test(use.factory(coopsearch_v0.env, **short(checker_config)))
    assert use.envs == 2
    use.check(checker_config)


def test_render(checker_config: dict[str, Any]) -> None:
    pytest.importorskip("pygame")
    use = PlannerUse()
    render_test(use.factory(coopsearch_v0.env, **short(checker_config)))
    use.check(checker_config)


def test_max_cycles(checker_config: dict[str, Any]) -> None:
    # max_cycles_test calls mod.parallel_env(max_cycles=4) and mod.env(max_cycles=4)
    config = {k: v for k, v in checker_config.items() if k != "max_steps"}
    use = PlannerUse()
    module = SimpleNamespace(
        parallel_env=use.factory(coopsearch_v0.parallel_env, **config),
        env=use.factory(coopsearch_v0.env, **config),
    )
    max_cycles_test(module)
    assert use.envs == 2
    use.check(checker_config)


def test_max_cycles_of_the_module() -> None:
    max_cycles_test(coopsearch_v0)


@pytest.mark.parametrize(
    ("action_mode", "teammate_policy"),
    [
        ("hybrid", "random"),
        ("hybrid", "idc"),
        ("control", "random"),
        ("discrete", "random"),
        ("discrete", "idc"),
    ],
)
def test_gymnasium_check_env(action_mode: str, teammate_policy: str) -> None:
    pytest.importorskip("pygame")  # check_env also renders in "human" mode
    env = gymnasium.make(
        coopsearch_env.gym_env.GYM_ENV_ID,
        action_mode=action_mode,
        teammate_policy=teammate_policy,
        max_steps=CHECKER_MAX_STEPS,
    )
    check_env(env.unwrapped)
    env.close()


def test_gymnasium_check_env_without_spec_render_checks() -> None:
    env = coopsearch_env.CoopSearchEnv(n_agents=3, max_steps=CHECKER_MAX_STEPS)
    check_env(env, skip_render_check=True)
    env.close()


def test_gymnasium_make_steps_through_an_episode() -> None:
    env = gymnasium.make(coopsearch_env.gym_env.GYM_ENV_ID, n_agents=4, max_steps=20)
    assert env.action_space == gymnasium.spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space and info == {}
    env.action_space.seed(0)
    steps = 0
    planned = []
    while True:
        action = env.action_space.sample()
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        assert obs in env.observation_space
        assert isinstance(reward, float)
        assert info["used_planner"] is bool(action[2] > 0)
        planned.append(info["used_planner"])
        if terminated or truncated:
            break
    assert steps == 20 and truncated
    assert "episode" in info
    assert any(planned) and not all(planned)
    env.close()


def test_gym_registration_is_not_repeated() -> None:
    import importlib

    importlib.reload(coopsearch_env)  # must not warn about re-registering (warnings are errors)
    assert coopsearch_env.gym_env.GYM_ENV_ID in gymnasium.registry


@pytest.mark.skipif(not hasattr(pettingzoo, "register"), reason="pettingzoo has no registry")
def test_pettingzoo_registry() -> None:
    par = pettingzoo.make("parallel", "coopsearch_env/coopsearch-v0", n_agents=2)
    assert isinstance(par, coopsearch_env.CoopSearchParallelEnv)
    aec = pettingzoo.make("aec", "coopsearch_env/coopsearch_v0", max_cycles=7, n_agents=2)
    assert isinstance(aec, pettingzoo.AECEnv)
    assert aec.unwrapped.config.max_steps == 7


@pytest.mark.parametrize("action_mode", ["hybrid", "control", "discrete"])
def test_supersuit_vector_env(action_mode: str) -> None:
    supersuit = pytest.importorskip("supersuit")
    n_agents, copies, max_steps = 3, 2, 6
    env = coopsearch_env.parallel_env(
        n_agents=n_agents, max_steps=max_steps, action_mode=action_mode
    )
    vec = supersuit.pettingzoo_env_to_vec_env_v1(env)
    vec = supersuit.concat_vec_envs_v1(vec, copies, num_cpus=0, base_class="gymnasium")
    obs, _ = vec.reset(seed=0)
    obs_dim = env.observation_space("agent_0").shape[0]
    assert obs.shape == (n_agents * copies, obs_dim)
    assert obs.dtype == np.float32
    rng = np.random.default_rng(0)
    planned = 0
    for step in range(1, 2 * max_steps + 1):
        actions: np.ndarray
        if action_mode == "discrete":
            actions = rng.integers(0, 12, size=n_agents * copies)  # 11: the planner
            wanted = actions == 11
        else:
            width = 3 if action_mode == "hybrid" else 2
            actions = rng.uniform(-1, 1, size=(n_agents * copies, width)).astype(np.float32)
            wanted = actions[:, 2] > 0 if action_mode == "hybrid" else np.zeros(len(actions), bool)
        obs, rewards, _, truncs, infos = vec.step(actions)
        assert obs.shape == (n_agents * copies, obs_dim)
        assert rewards.shape == (n_agents * copies,)
        assert bool(np.all(truncs)) == (step % max_steps == 0)  # auto-reset after truncation
        assert [info["used_planner"] for info in infos] == wanted.tolist()
        planned += int(wanted.sum())
    assert (planned > 0) == (action_mode != "control")
    vec.close()


#: The one warning a "human" env gives where no window can open (coopsearch_env.rendering).
NO_WINDOW_WARNING = r'^render_mode="human" shows nothing here: .*render_mode="rgb_array"'


def without_a_display(monkeypatch: pytest.MonkeyPatch) -> None:
    """A headless Linux CI machine: no X11, no Wayland, no SDL driver chosen."""
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(sys, "platform", "linux")


def our_warnings(record: pytest.WarningsRecorder) -> list[str]:
    return [str(w.message) for w in record if re.match(NO_WINDOW_WARNING, str(w.message))]


def test_gymnasium_check_env_on_a_headless_machine(monkeypatch: pytest.MonkeyPatch) -> None:
    """check_env with its default arguments makes one env per listed render mode, "human"
    included: that env warns once, shows nothing, and every check passes."""
    without_a_display(monkeypatch)
    env = gymnasium.make("coopsearch_env:coopsearch_env/CoopSearch-v0")
    # pytest.warns re-raises any other warning when it exits (and warnings are errors)
    with pytest.warns(UserWarning, match=NO_WINDOW_WARNING) as record:
        check_env(env.unwrapped)
    assert len(our_warnings(record)) == 1, our_warnings(record)
    env.close()


def test_pettingzoo_render_test_on_a_headless_machine(monkeypatch: pytest.MonkeyPatch) -> None:
    """render_test makes the env in "human" mode twice (once for its metadata) and steps it."""
    without_a_display(monkeypatch)
    use = PlannerUse()
    with pytest.warns(UserWarning, match=NO_WINDOW_WARNING) as record:
        render_test(use.factory(coopsearch_v0.env, max_steps=CHECKER_MAX_STEPS))
    assert len(our_warnings(record)) == 2, our_warnings(record)  # one per "human" env
    use.check({})
