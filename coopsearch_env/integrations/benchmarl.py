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

``CoopSearchTask.COOPSEARCH.get_from_yaml()`` (and ``get_task()`` without a config) loads the
task config shipped in this package, ``conf/task/coopsearch/coopsearch.yaml`` beside this
module (:func:`task_yaml`): BenchMARL would look for it in its own install. Importing this
module also enters the task in BenchMARL's registry as ``coopsearch/coopsearch``, so that its
hydra route finds it: from a script that imports this module and calls
``benchmarl.run.hydra_experiment()``, give ``task=coopsearch/coopsearch`` and
``hydra.searchpath=[pkg://coopsearch_env.integrations.conf]`` (:data:`HYDRA_SEARCHPATH`).

The task config is any set of :class:`coopsearch_env.CoopSearchConfig` fields, plus
``num_threads``; a bad one raises when the task is made, naming the field. BenchMARL picks
continuous (``"control"``) or discrete actions per algorithm; give ``action_mode="hybrid"`` to
let a continuous learner call the IDC planner.
The state (``"state"``) feeds centralised critics; the reward terms and events are the
group's info, and the episode metrics are logged as ``coopsearch/<metric>``.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from benchmarl.environments import task_config_registry
from benchmarl.environments.common import Task, TaskClass
from benchmarl.utils import _read_yaml_config
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import EnvBase

from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.integrations.torchrl import GROUP, CoopSearchTorchRLEnv

__all__ = [
    "CONF_DIR",
    "HYDRA_SEARCHPATH",
    "CoopSearchTask",
    "CoopSearchTaskClass",
    "check_task_config",
    "task_yaml",
]

#: The task configs shipped with the package, laid out as BenchMARL's ``conf`` folder.
CONF_DIR = Path(__file__).resolve().parent / "conf"
#: The hydra search path entry that makes ``task=coopsearch/coopsearch`` resolve.
HYDRA_SEARCHPATH = "pkg://coopsearch_env.integrations.conf"


def check_task_config(config: Any, source: str = "the task config") -> dict[str, Any]:
    """``config`` as a dict, once it is known to make an env: CoopSearchConfig fields (an
    unknown or out-of-range one raises ValueError naming it) and ``num_threads``."""
    if not isinstance(config, Mapping):
        raise TypeError(
            f"{source} must be a mapping of CoopSearchConfig fields (plus num_threads), not "
            f"{type(config).__name__}"
        )
    checked: dict[str, Any] = dict(config)
    num_threads = checked.get("num_threads")
    if num_threads is not None and (
        not isinstance(num_threads, int) or isinstance(num_threads, bool) or num_threads < 1
    ):
        raise ValueError(
            f"{source}: num_threads={num_threads!r} must be null (every core) or a positive integer"
        )
    fields = {key: value for key, value in checked.items() if key != "num_threads"}
    try:
        made = CoopSearchConfig.from_kwargs(**fields)
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"{source}: {exc}") from None
    if made.render_mode is not None:
        raise ValueError(
            f"{source}: render_mode={made.render_mode!r} is not supported (BenchMARL runs the "
            "vector env, which does not render); allowed values: None"
        )
    return checked


def task_yaml(task: Task) -> Path:
    """The yaml file shipped for ``task``: ``conf/task/<environment>/<task>.yaml``."""
    return CONF_DIR / "task" / str(task.env_name()) / f"{task.name.lower()}.yaml"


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

    def get_task(self, config: dict[str, Any] | None = None) -> TaskClass:
        """The task with ``config``, checked (see :func:`check_task_config`); without one, the
        shipped yaml's (:meth:`get_from_yaml`)."""
        if config is None:
            return self.get_from_yaml()
        return self.associated_class()(name=self.name, config=check_task_config(config))

    def get_from_yaml(self, path: str | Path | None = None) -> TaskClass:
        """The task with the config in the yaml file ``path``; by default the one shipped in
        this package (:func:`task_yaml`), where BenchMARL's own method would look in its
        install instead."""
        file = task_yaml(self) if path is None else Path(path)
        config = _read_yaml_config(str(file))  # as BenchMARL reads its own: without "defaults"
        return self.get_task(config=check_task_config(config, source=str(file)))


# BenchMARL's registry of "environment/task" names, which its hydra route looks tasks up in
for _task in CoopSearchTask.__members__.values():
    task_config_registry.setdefault(f"{_task.env_name()}/{_task.name.lower()}", _task)
