"""BenchMARL: cooperative search as a task, so that its algorithms (MAPPO, IPPO, MASAC, ...)
run on the vector env with no user code.

    >>> from benchmarl.algorithms import MappoConfig
    >>> from benchmarl.experiment import Experiment, ExperimentConfig
    >>> from benchmarl.models import MlpConfig
    >>> from coopsearch_env.integrations.benchmarl import CoopSearchTask
    >>> task = CoopSearchTask.COOPSEARCH.get_task(config={"n_agents": 6, "max_steps": 400})
    >>> mlp = MlpConfig.get_from_yaml()
    >>> Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=mlp,
    ...            critic_model_config=mlp, seed=0, config=ExperimentConfig.get_from_yaml()).run()

The task config is any set of :class:`coopsearch_env.CoopSearchConfig` fields, plus
``num_threads``. BenchMARL picks continuous (``"control"``) or discrete actions per
algorithm; give ``action_mode="hybrid"`` to let a continuous learner call the IDC planner.
The state (``"state"``) feeds centralised critics; the reward terms and events are the
group's info, and the episode metrics are logged as ``coopsearch/<metric>``.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import torch
from benchmarl.environments.common import Task, TaskClass
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import EnvBase

from coopsearch_env.integrations.torchrl import GROUP, CoopSearchTorchRLEnv

__all__ = ["CoopSearchTask", "CoopSearchTaskClass"]


class CoopSearchTaskClass(TaskClass):  # type: ignore[misc]
    """How BenchMARL builds and reads the cooperative-search env."""

    def get_env_fun(
        self,
        num_envs: int,
        continuous_actions: bool,
        seed: int | None,
        device: Any,
    ) -> Callable[[], EnvBase]:
        config = copy.deepcopy(dict(self.config))
        num_threads = config.pop("num_threads", None)
        if "action_mode" not in config:
            config["action_mode"] = "control" if continuous_actions else "discrete"

        def make() -> EnvBase:
            env = CoopSearchTorchRLEnv(num_envs, num_threads=num_threads, device=device, **config)
            if seed is not None:
                env.set_seed(seed)
            return env

        return make

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return int(env.venv.config.max_steps)

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return dict(env.group_map)

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched
        return Composite(
            {GROUP: Composite({"observation": spec[GROUP, "observation"]}, shape=spec[GROUP].shape)}
        )

    def info_spec(self, env: EnvBase) -> Composite | None:
        spec = env.full_observation_spec_unbatched
        return Composite({GROUP: Composite({"info": spec[GROUP, "info"]}, shape=spec[GROUP].shape)})

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite({"state": env.full_observation_spec_unbatched["state"]})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return "coopsearch"

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """The mean of every episode metric over the episodes that ended in the batch."""
        episode = batch.get(("next", "episode"), None)
        if episode is None:
            return {}
        out = {}
        for name, values in episode.items():
            finished = values[~torch.isnan(values)]
            if finished.numel():
                out[f"coopsearch/{name}"] = float(finished.mean())
        return out


class CoopSearchTask(Task):  # type: ignore[misc]
    """The tasks of this environment: one, configured by the task config."""

    COOPSEARCH = None

    @staticmethod
    def associated_class() -> type[TaskClass]:
        return CoopSearchTaskClass
