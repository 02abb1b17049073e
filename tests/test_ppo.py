"""baselines/ppo.py, the lean PPO: GAE and the clipped loss against hand-computed values, the
running statistics against SB3's, determinism, and ``train.py --learner lean`` end to end (a
tiny task it learns, an exported actor equal to the trained network, a bit-for-bit resume)."""

from __future__ import annotations

import csv
import functools
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import BASELINES, TESTS, run_script

torch = pytest.importorskip("torch")

if str(BASELINES) not in sys.path:
    sys.path.insert(0, str(BASELINES))

import ppo  # noqa: E402

from coopsearch_env.learned import LearnedWeights, load_weights  # noqa: E402
from coopsearch_env.vector import CoopSearchVectorEnv  # noqa: E402

SCRIPT = BASELINES / "train.py"

#: The tiny task of tests/test_train.py (two agents sweeping a small box, no targets).
TINY_CONFIG = {
    "n_agents": 2,
    "max_steps": 50,
    "width": 60,
    "height": 40,
    "grid": [6, 4],
    "n_targets": 0,
    "penalty_obstacle_collision": 0,
}
TINY = [
    "--learner", "lean", "--agents", "2", "--num-envs", "4", "--n-steps", "25",
    "--batch-size", "100", "--n-epochs", "4", "--learning-rate", "1e-3", "--net", "32", "32",
    "--no-normalize-reward", "--config", "max_steps=50", "--config", "width=60",
    "--config", "height=40", "--config", "grid=[6,4]", "--config", "n_targets=0",
    "--config", "penalty_obstacle_collision=0", "--total-steps", "6000",
    "--eval-every", "2000", "--eval-episodes", "8", "--no-progress",
]  # fmt: skip


run_train = functools.partial(run_script, SCRIPT, cwd=TESTS)


# ------------------------------------------------------------------------------ the maths
def test_gae_equals_a_hand_computed_rollout() -> None:
    # one slot, three steps; the observation of step 2 begins a new episode
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[0.5], [1.0], [1.5]])
    starts = torch.tensor([[1.0], [0.0], [1.0]])
    advantages, returns = ppo.gae(
        rewards, values, starts, torch.tensor([2.0]), torch.tensor([0.0]), 0.9, 0.8
    )
    # t=2: 3 + 0.9 * 2.0 - 1.5 = 3.3 (bootstrapped from the value after the rollout)
    # t=1: the episode ends here: 2 - 1.0 = 1.0
    # t=0: 1 + 0.9 * 1.0 - 0.5 = 1.4, plus 0.9 * 0.8 * 1.0 = 2.12
    assert advantages[:, 0].tolist() == pytest.approx([2.12, 1.0, 3.3], abs=1e-6)
    assert returns[:, 0].tolist() == pytest.approx([2.62, 2.0, 4.8], abs=1e-6)
    # a done after the last step cuts the bootstrap
    cut, _ = ppo.gae(rewards, values, starts, torch.tensor([2.0]), torch.tensor([1.0]), 0.9, 0.8)
    assert float(cut[2, 0]) == pytest.approx(1.5)


def test_the_clipped_loss_equals_a_hand_computed_value() -> None:
    loss, parts = ppo.ppo_loss(
        log_prob=torch.tensor([0.5, -0.5]),
        old_log_prob=torch.tensor([0.0, 0.0]),
        advantages=torch.tensor([1.0, -1.0]),  # normalised: +-1 / sqrt(2)
        values=torch.tensor([0.0, 1.0]),
        returns=torch.tensor([1.0, 1.0]),
        entropy=torch.tensor(1.5),
        clip_range=0.2,
        ent_coef=0.01,
        vf_coef=0.5,
    )
    a = 1.0 / (math.sqrt(2.0) + 1e-8)
    # ratio e^0.5 = 1.65 with A > 0: clipped to 1.2; ratio e^-0.5 = 0.61 with A < 0: clipped
    # to 0.8 (the clipped term is the smaller one in both)
    surrogate = (a * 1.2 + -a * 0.8) / 2
    policy = -surrogate
    expected = policy + 0.01 * -1.5 + 0.5 * 0.5
    assert float(parts["policy"]) == pytest.approx(policy, abs=1e-6)
    assert float(parts["value"]) == pytest.approx(0.5)
    assert float(parts["entropy"]) == pytest.approx(-1.5)
    assert float(parts["clip_fraction"]) == 1.0
    kl = ((math.exp(0.5) - 1) - 0.5 + (math.exp(-0.5) - 1) + 0.5) / 2
    assert float(parts["approx_kl"]) == pytest.approx(kl, abs=1e-6)
    assert float(loss) == pytest.approx(expected, abs=1e-6)


def test_each_networks_part_of_the_loss_gives_the_whole_losss_gradients_bit_for_bit() -> None:
    """The update backpropagates the actor's part of the loss and the critic's separately, the
    critic's on another thread: the gradients are those of the whole loss, bit for bit."""
    from concurrent.futures import ThreadPoolExecutor

    torch.manual_seed(0)
    net = ppo.ActorCritic(9, 2, (32, 32), "tanh", -0.5)
    g = torch.Generator().manual_seed(1)
    x, actions = torch.randn(64, 9, generator=g), torch.randn(64, 2, generator=g)
    old, advantages, returns = (torch.randn(64, generator=g) for _ in range(3))
    coefs = {"clip_range": 0.2, "ent_coef": 0.01}

    def gradients() -> list[torch.Tensor]:
        out = [p.grad.clone() for p in net.parameters() if p.grad is not None]
        net.zero_grad(set_to_none=True)
        return out

    log_prob = net.log_prob(actions, net.mean(x))
    loss, parts = ppo.ppo_loss(
        log_prob, old, advantages, net.value(x), returns, net.entropy(), vf_coef=0.5, **coefs
    )
    loss.backward()
    whole = gradients()

    def critic() -> torch.Tensor:
        value = ppo.value_loss(net.value(x), returns)
        (0.5 * value).backward()
        return value

    with ThreadPoolExecutor(1) as pool:
        beside = pool.submit(critic)
        actor, actor_parts = ppo.policy_loss(
            net.log_prob(actions, net.mean(x)), old, advantages, net.entropy(), **coefs
        )
        actor.backward()
        value = beside.result()
    split = gradients()
    assert len(whole) == len(split) == len(list(net.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(whole, split, strict=True))
    assert torch.equal(parts["value"], value.detach())
    assert all(torch.equal(parts[k], v) for k, v in actor_parts.items())


def test_log_prob_and_entropy_are_the_diagonal_gaussians() -> None:
    net = ppo.ActorCritic(5, 3, (8,), "tanh", -0.3)
    x = torch.randn(7, 5, generator=torch.Generator().manual_seed(0))
    actions = torch.randn(7, 3, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        mean = net.mean(x)
        normal = torch.distributions.Normal(mean, torch.exp(net.log_std))
        assert torch.allclose(net.log_prob(actions, mean), normal.log_prob(actions).sum(-1))
        assert torch.allclose(net.entropy(), normal.entropy().sum(-1)[0])


def test_running_statistics_equal_sb3s() -> None:
    common = pytest.importorskip("stable_baselines3.common.running_mean_std")
    ours, theirs = ppo.RunningMeanStd((3,)), common.RunningMeanStd(shape=(3,))
    rng = np.random.default_rng(0)
    for size in (1, 5, 64):
        batch = rng.normal(2.0, 3.0, (size, 3))
        ours.update(batch)
        theirs.update(batch)
    np.testing.assert_allclose(ours.mean, theirs.mean, rtol=1e-12)
    np.testing.assert_allclose(ours.var, theirs.var, rtol=1e-12)
    assert ours.count == pytest.approx(theirs.count)


# ------------------------------------------------------------------------------ the learner
def _learner(seed: int, **settings: object) -> ppo.LeanPPO:
    env = CoopSearchVectorEnv(
        3, num_threads=1, autoreset_mode="same_step", copy=False, **TINY_CONFIG
    )
    defaults = {"n_steps": 30, "batch_size": 60, "n_epochs": 2, "net": (16, 16)}
    learner = ppo.LeanPPO(env, ppo.PPOSettings(**{**defaults, **settings}), seed, device="cpu")
    learner.reset(seed=100)
    return learner


@pytest.mark.parametrize(
    ("settings", "threads"),
    [
        ({}, 1),
        ({"normalize_obs": True, "features": "egocentric", "target_kl": 0.01}, 1),
        ({"features": "egocentric"}, 2),  # the update on two threads, the rollout on one
    ],
)
def test_the_same_seed_gives_the_same_weights_bit_for_bit(
    settings: dict[str, object], threads: int
) -> None:
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        states = []
        for seed in (7, 7, 8):
            learner = _learner(seed, **settings)
            for _ in range(3):  # 45 episodes end within these rollouts
                learner.collect()
                learner.update()
            states.append(learner.state_dict()["net"])
            assert torch.get_num_threads() == threads  # as the caller set them
    finally:
        torch.set_num_threads(before)
    assert all(torch.equal(states[0][k], states[1][k]) for k in states[0])
    assert not torch.equal(states[0]["actor.0.weight"], states[2]["actor.0.weight"])


def _torch_rollout(learner: ppo.LeanPPO) -> dict[str, torch.Tensor]:
    """One rollout of ``learner`` (just reset or collected) the way the lean learner ran it
    in torch before its rollout moved to numpy arrays, the core's actor and one critic pass:
    both networks on each step's batch, the noise from its generator, SB3's reward scaling
    and timeout bootstrap; the buffers, the value after the rollout and its episode starts."""
    s, net = learner.s, learner.net
    x = torch.from_numpy(learner._inputs_np[learner._row].copy())
    starts = torch.from_numpy(learner._starts_np[learner._row].copy())
    rows: dict[str, list[torch.Tensor]] = {
        k: [] for k in ("obs", "actions", "log_prob", "values", "rewards", "starts")
    }
    cut = 0
    for _ in range(s.n_steps):
        with torch.no_grad():
            mean, value = net.mean(x), net.value(x)
            noise = torch.randn(mean.shape, generator=learner.noise)
            actions = mean + torch.exp(net.log_std) * noise
            log_prob = net.log_prob(actions, mean)
        step = learner.env.step(actions.clamp(-1.0, 1.0).numpy())
        raw = step.rewards.astype(np.float64)
        done = step.terminated | step.truncated
        following = learner.inputs(step.obs, update=True)
        learner.discounted = learner.discounted * s.gamma + raw
        learner.ret_rms.update(learner.discounted)
        scaled = np.clip(raw / np.sqrt(learner.ret_rms.var + 1e-8), -10.0, 10.0)
        learner.discounted[done] = 0.0
        reward = torch.from_numpy(scaled.astype(np.float32))
        if len(step.cut_slots):
            cut += len(step.cut_slots)
            with torch.no_grad():
                tail = net.value(learner.inputs(step.cut_obs, update=False))
            reward[torch.from_numpy(step.cut_slots)] += s.gamma * tail
        for key, row in zip(rows, (x, actions, log_prob, value, reward, starts), strict=True):
            rows[key].append(row)
        starts, x = torch.from_numpy(done.astype(np.float32)), following
    out = {key: torch.stack(value) for key, value in rows.items()}
    with torch.no_grad():
        out["last_values"] = net.value(x)
    out["last_starts"], out["cut"] = starts, torch.tensor(cut)
    return out


def test_the_rollout_equals_the_torch_one_and_so_does_the_update() -> None:
    """The rollout's buffers (inputs, actions, log-probabilities, values, rewards with the
    timeout bootstrap, episode starts) equal those of a rollout written in torch as the
    learner ran it before (same seeds, same env), to float32 rounding; and the update from
    either set of buffers gives the same weights and losses."""
    settings = {"normalize_obs": True, "features": "egocentric", "n_epochs": 2}
    ours, theirs = _learner(11, **settings), _learner(11, **settings)
    for rollout in range(3):  # the episodes of 50 steps are cut within the second rollout
        reference = _torch_rollout(theirs)
        ours.collect()
        losses = ours.update()
        assert int(reference["cut"]) == (6 if rollout == 1 else 0)  # every slot, at step 50
        buffers = {
            "obs": ours.buf_obs,
            "actions": ours.buf_actions,
            "log_prob": ours.buf_log_prob,
            "values": ours.buf_values,
            "rewards": ours.buf_rewards,
            "starts": ours.buf_starts,
            "last_values": ours._last_values,
            "last_starts": torch.from_numpy(ours._starts_np[ours.s.n_steps]),
        }
        for key, value in buffers.items():
            torch.testing.assert_close(value, reference[key], rtol=1e-5, atol=1e-5, msg=key)
        # the update from the torch rollout's buffers
        t = theirs.s.n_steps
        theirs._inputs_np[:t] = reference["obs"].numpy()
        theirs._inputs_np[t] = ours._inputs_np[t]  # (the next rollout's start)
        theirs._actions_np[...] = reference["actions"].numpy()
        theirs._log_prob_np[...] = reference["log_prob"].numpy()
        theirs._rewards_np[...] = reference["rewards"].numpy()
        theirs._starts_np[:t] = reference["starts"].numpy()
        theirs._starts_np[t] = reference["last_starts"].numpy()
        theirs.buf_values, theirs._last_values = reference["values"], reference["last_values"]
        theirs._row, theirs._valued, theirs.num_timesteps = t, True, ours.num_timesteps
        reference_losses = theirs.update()
        for key, value in losses.items():
            assert value == pytest.approx(reference_losses[key], rel=1e-4, abs=1e-6), key
        for key, value in ours.net.state_dict().items():
            torch.testing.assert_close(value, theirs.net.state_dict()[key], rtol=1e-4, atol=1e-6)
        assert ours.timings["inference_s"] > 0 and ours.timings["env_s"] > 0


def test_the_exported_actor_is_the_networks_mean_action() -> None:
    learner = _learner(3, normalize_obs=True, features="egocentric")
    learner.collect()
    learner.update()
    weights = learner.export({"note": "test"})
    assert isinstance(weights, LearnedWeights)
    raw = np.random.default_rng(0).uniform(0, 1, (50, learner.obs_dim)).astype(np.float32)
    raw[:, 2], raw[:, 3] = np.cos(raw[:, 4] * 6), np.sin(raw[:, 4] * 6)  # a valid heading
    with torch.no_grad():
        expected = learner.net.mean(learner.inputs(raw, update=False)).clamp(-1, 1).numpy()
    np.testing.assert_allclose(weights.forward(raw), expected, atol=1e-5)


def _moded_learner(seed: int, mode: str, **settings: object) -> ppo.LeanPPO:
    env = CoopSearchVectorEnv(
        3, num_threads=1, autoreset_mode="same_step", copy=False, action_mode=mode,
        **TINY_CONFIG,
    )  # fmt: skip
    defaults = {"n_steps": 30, "batch_size": 60, "net": (16, 16), "normalize_reward": False}
    return ppo.LeanPPO(env, ppo.PPOSettings(**{**defaults, **settings}), seed, device="cpu")


def _hybrid_learner(seed: int, **settings: object) -> ppo.LeanPPO:
    return _moded_learner(seed, "hybrid", **settings)


def test_the_plan_cost_is_paid_by_the_learner_for_each_planned_step_only() -> None:
    buffers = []
    for cost in (0.0, 0.25):
        learner = _hybrid_learner(5, plan_cost=cost)
        learner.reset(seed=100)
        learner.collect()
        planned = (learner.buf_actions[..., 2].clamp(-1, 1) > 0).float()
        buffers.append((learner.buf_rewards.clone(), planned))
    (free, planned), (paid, planned_again) = buffers
    assert torch.equal(planned, planned_again)  # the same actions: the cost changes no step
    assert 0 < float(planned.mean()) < 1
    torch.testing.assert_close(paid, free - 0.25 * planned, rtol=0, atol=1e-6)


def test_a_control_actor_starts_a_hybrid_one_with_its_controls_and_a_set_gate() -> None:
    control = _moded_learner(3, "control")
    control.reset(seed=100)
    control.collect()
    control.update()
    weights = control.export({})
    hybrid = _hybrid_learner(4)
    hybrid.init_actor(weights, gate_bias=-0.5)
    raw = np.random.default_rng(1).uniform(0, 1, (40, hybrid.obs_dim)).astype(np.float32)
    raw[:, 2], raw[:, 3] = np.cos(raw[:, 4] * 6), np.sin(raw[:, 4] * 6)
    with torch.no_grad():
        mean = hybrid.net.mean(hybrid.inputs(raw, update=False)).numpy()
    np.testing.assert_allclose(mean[:, :2], weights.forward(raw), atol=1e-5)
    np.testing.assert_array_equal(mean[:, 2], -0.5)
    # the gate's own exploration: its log std apart, the controls' as set
    quiet = _hybrid_learner(4, log_std_init=-2.5, gate_log_std=-0.7)
    np.testing.assert_allclose(quiet.net.log_std.detach().numpy(), [-2.5, -2.5, -0.7])
    assert torch.equal(_moded_learner(4, "control", gate_log_std=-0.7).net.log_std.detach(),
                       torch.full((2,), -0.5))  # fmt: skip
    # other layers or features are refused by name
    other = _hybrid_learner(4, net=(16, 8))
    with pytest.raises(ValueError, match="layers"):
        other.init_actor(weights)
    with pytest.raises(ValueError, match="features"):
        _hybrid_learner(4, features="egocentric").init_actor(weights)


def test_freeze_controls_trains_the_gate_alone() -> None:
    control = _moded_learner(3, "control")
    weights = control.export({})
    hybrid = _hybrid_learner(4, freeze_controls=True)
    hybrid.init_actor(weights)
    before = {k: v.clone() for k, v in hybrid.net.state_dict().items()}
    hybrid.reset(seed=100)
    for _ in range(2):
        hybrid.collect()
        hybrid.update()
    after = hybrid.net.state_dict()
    for name, value in before.items():
        if name.startswith("actor."):
            assert torch.equal(after[name], value), name
    for name in ("action_head.weight", "action_head.bias", "log_std"):
        assert torch.equal(after[name][:2], before[name][:2]), name
        assert not torch.equal(after[name][2:], before[name][2:]), name  # the gate moved
    assert any(not torch.equal(after[k], v) for k, v in before.items() if k.startswith("critic"))


def test_a_mix_of_envs_steps_each_with_its_own_rows_and_seeds() -> None:
    def env(n: int, count: int) -> CoopSearchVectorEnv:
        config = {**TINY_CONFIG, "n_agents": n, "action_mode": "control"}
        return CoopSearchVectorEnv(count, autoreset_mode="same_step", copy=False, **config)

    mix = ppo.EnvMix([env(2, 2), env(3, 1)])
    assert (mix.slots, mix.num_envs, list(mix.slot_starts)) == (7, 3, [0, 4, 7])
    alone = [env(2, 2), env(3, 1)]
    obs = mix.reset(seed=40)
    expected = np.concatenate(
        [alone[0].reset(seed=40)[0].reshape(4, -1), alone[1].reset(seed=42)[0].reshape(3, -1)]
    )
    np.testing.assert_array_equal(obs, expected)
    actions = np.random.default_rng(0).uniform(-1, 1, (7, 2)).astype(np.float32)
    step = mix.step(actions)
    first = alone[0].step(actions[:4].reshape(2, 2, 2))
    second = alone[1].step(actions[4:].reshape(1, 3, 2))
    np.testing.assert_array_equal(step.obs[4:], second[0].reshape(3, -1))
    np.testing.assert_array_equal(step.rewards, np.concatenate([first[1], second[1]], axis=None))
    mix.close()
    with pytest.raises(ValueError, match="one network needs one layout"):
        ppo.EnvMix([env(2, 1), CoopSearchVectorEnv(1, autoreset_mode="same_step", copy=False)])


def test_a_shielded_mix_steps_with_the_filtered_actions() -> None:
    """With ``shield`` the mix steps each env with the safety filter's actions: full speed
    straight ahead hits the walls of a small area without it, never with it."""
    config = {**TINY_CONFIG, "n_agents": 2, "action_mode": "control", "max_steps": 400}

    def hits(shield: bool) -> float:
        env = CoopSearchVectorEnv(2, autoreset_mode="same_step", copy=False, **config)
        mix = ppo.EnvMix(env, shield=shield)
        mix.reset(seed=3)
        total = 0.0
        for _ in range(60):
            mix.step(np.tile(np.float32([1.0, 0.0]), (mix.slots, 1)))
            total += sum(float(env.core.env_metrics(i)["obstacle_collisions"]) for i in range(2))
        mix.close()
        return total

    assert hits(shield=False) > 0
    assert hits(shield=True) == 0


def test_bad_envs_are_refused_by_name() -> None:
    env = CoopSearchVectorEnv(2, autoreset_mode="next_step", copy=False, **TINY_CONFIG)
    with pytest.raises(ValueError, match="same_step"):
        ppo.LeanPPO(env, ppo.PPOSettings(n_steps=10, batch_size=40), 0)
    env = CoopSearchVectorEnv(2, autoreset_mode="same_step", copy=False, **TINY_CONFIG)
    with pytest.raises(ValueError, match="must divide the rollout of 40"):
        ppo.LeanPPO(env, ppo.PPOSettings(n_steps=10, batch_size=30), 0)


# ------------------------------------------------------------------------------ train.py
@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("lean") / "run"
    done = run_train(*TINY, "--out", out)
    assert done.returncode == 0, done.stderr
    assert "lean PPO, this session: env" in done.stdout
    return out


def _evals(out: Path) -> list[dict[str, str]]:
    with open(out / "progress.csv", newline="") as handle:
        return [r for r in csv.DictReader(handle) if r["kind"] == "eval"]


def test_train_py_lean_learns_the_tiny_task_and_exports_a_loadable_actor(trained: Path) -> None:
    # held-out return and M'[eta]: untrained 0.67 and 0.37, after 6000 agent-steps 1.15 and
    # 0.15 (SB3 on the same task, tests/test_train.py: 1.12 and 0.15)
    evals = _evals(trained)
    assert [int(r["step"]) for r in evals] == [0, 2000, 4000, 6000]
    first, last = evals[0], evals[-1]
    assert float(last["return_mean"]) > float(first["return_mean"]) + 0.3
    assert float(last["mean_uncertainty"]) < float(first["mean_uncertainty"]) - 0.1
    weights = load_weights(trained / "policy.npz")
    assert weights.metadata["options"]["learner"] == "lean"
    assert weights.metadata["total_steps"] == 6000
    latest = (trained / "checkpoints" / "latest").read_text().strip()
    assert (trained / "checkpoints" / latest / "learner.pt").is_file()


def test_train_py_lean_resumes_bit_for_bit(trained: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    stopped = run_train(*TINY, "--out", out, "--stop-after", "2000")
    assert stopped.returncode == 0, stopped.stderr
    resumed = run_train(*TINY, "--out", out, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    a, b = load_weights(trained / "policy.npz"), load_weights(out / "policy.npz")
    for wa, wb in zip(a.weights + a.biases, b.weights + b.biases):
        np.testing.assert_array_equal(wa, wb)
    assert [r["mean_uncertainty"] for r in _evals(trained)] == [
        r["mean_uncertainty"] for r in _evals(out)
    ]


def test_train_py_imitate_starts_ppo_from_idcs_actions_and_resumes_without_cloning_again(
    trained: Path, tmp_path: Path
) -> None:
    cloned = [*TINY, "--imitate", "6000", "--imitate-epochs", "60", "--critic-warmup", "1"]
    done = run_train(*cloned, "--out", tmp_path / "whole")
    assert done.returncode == 0, done.stderr
    # 6,000 agent-steps of IDC but the 120 ending an episode (the next observation is the
    # new episode's)
    assert "cloned IDC: 5,880 demonstrations" in done.stdout
    meta = load_weights(tmp_path / "whole" / "policy.npz").metadata
    assert meta["imitation"]["demonstrations"] == 5880
    assert meta["imitation"]["last_loss"] < 0.5 * meta["imitation"]["first_loss"]
    # before any PPO step the cloned actor already sweeps (0.15; IDC itself 0.11): the
    # untrained one leaves 0.37
    untrained, start = _evals(trained)[0], _evals(tmp_path / "whole")[0]
    assert float(start["mean_uncertainty"]) < float(untrained["mean_uncertainty"]) - 0.1
    stopped = run_train(*cloned, "--out", tmp_path / "split", "--stop-after", "2000")
    resumed = run_train(*cloned, "--out", tmp_path / "split", "--resume")
    assert stopped.returncode == resumed.returncode == 0, resumed.stderr
    assert "cloned IDC" not in resumed.stdout
    a, b = (load_weights(tmp_path / run / "policy.npz") for run in ("whole", "split"))
    for wa, wb in zip(a.weights + a.biases, b.weights + b.biases, strict=True):
        np.testing.assert_array_equal(wa, wb)
    assert b.metadata["imitation"] == meta["imitation"] | {
        k: b.metadata["imitation"][k] for k in ("collect_s", "fit_s")
    }


def test_each_learner_has_its_own_ppo_defaults_unless_given() -> None:
    import train

    sb3, lean = train.parse_args([]), train.parse_args(["--learner", "lean"])
    assert (sb3.n_epochs, sb3.batch_size, sb3.learning_rate) == (4, 6400, 3e-4)
    assert (lean.n_epochs, lean.batch_size, lean.learning_rate) == (1, 1600, 1e-3)
    given = train.parse_args(["--learner", "lean", "--n-epochs", "3", "--batch-size", "800"])
    assert (given.n_epochs, given.batch_size, given.learning_rate) == (3, 800, 1e-3)
    assert train.learner_defaults(given, "sb3").n_epochs == 3


def test_the_suite_mixture_holds_every_preset_at_every_team_size() -> None:
    import train

    from coopsearch_env import presets
    from coopsearch_env.config import CoopSearchConfig

    base = CoopSearchConfig.from_kwargs(obs_rays=4, obs_prior=True, action_mode="control")
    members = train.suite_configs(base)
    assert len(members) == len(train.SUITE_PRESETS) * len(train.SUITE_AGENTS) == 20
    seen = {(label.split()[0], c.n_agents) for label, c in members}
    assert seen == {(p, n) for p in train.SUITE_PRESETS for n in train.SUITE_AGENTS}
    for label, config in members:
        preset = label.split()[0]
        for key, value in presets()[preset].items():
            assert (
                config.to_dict()[key] == CoopSearchConfig.from_kwargs(**{key: value}).to_dict()[key]
            )
        # the base's observation parts and mode reach every member: one layout for one network
        assert (config.obs_rays, config.obs_prior, config.action_mode) == (4, True, "control")
    for preset in train.SUITE_PRESETS:  # each preset meets more than one noise level
        assert len({c.sigma for label, c in members if label.startswith(preset + " ")}) > 1
    with pytest.raises(train.TrainError, match="only with --learner lean"):
        train.parse_args(["--learner", "sb3", "--suite"])
