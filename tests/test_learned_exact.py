"""The core's actor computes each output in the one documented order (``rust/core/src/learned/
mlp.rs``), bit for bit, in every batch: checked against that order written out in numpy float32
(lane ``l`` of eight adds ``w[o, i] * x[i]`` for ``i = l, l + 8, ...``, the lanes then combined
as ``((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7))``, then the bias), for a network of the
shipped actors' size. Another order of the sums, a fused multiply-add or a kernel that let one
row's result depend on its neighbours in the batch would change bits here. (``tanh`` is left
to the Rust tests, which compare the core's with ``libm::tanhf`` over every float32: numpy's
float32 ``tanh`` is another function.)
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from coopsearch_env import _core

SIZES = (601, 128, 128, 3)
ACTIVATIONS = ("relu", "identity", "identity")
LANES = 8


def wide(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Values of many magnitudes, so that any other order of a sum changes its bits."""
    unit = rng.uniform(-1.0, 1.0, shape)
    return (unit * 10.0 ** rng.integers(-4, 5, shape)).astype(np.float32)


def reference(
    weights: list[np.ndarray],
    biases: list[np.ndarray],
    activations: tuple[str, ...],
    x: np.ndarray,
    clip: bool = True,
    tree: bool = True,
) -> np.ndarray:
    """The documented order in float32, every product and sum rounded on its own (with
    ``tree=False`` the lanes added one after another instead, for the test of the test)."""
    v = x.astype(np.float32)
    for w, b, act in zip(weights, biases, activations, strict=True):
        outputs, inputs = w.shape
        width = -(-inputs // LANES) * LANES
        wp = np.zeros((outputs, width), np.float32)
        wp[:, :inputs] = w
        vp = np.zeros((len(v), width), np.float32)
        vp[:, :inputs] = v
        lanes = np.zeros((len(v), outputs, LANES), np.float32)
        for i in range(0, width, LANES):
            product = wp[None, :, i : i + LANES] * vp[:, None, i : i + LANES]
            lanes = lanes + product
        s = [lanes[..., k] for k in range(LANES)]
        total = ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7]))
        if not tree:
            total = s[0]
            for lane in s[1:]:
                total = total + lane
        v = total + b
        if act == "relu":
            v = np.where(v < 0, np.float32(0.0), v)
    return np.clip(v, np.float32(-1.0), np.float32(1.0)) if clip else v


@pytest.fixture(scope="module")
def network() -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Weights of many magnitudes, each layer scaled so that its outputs on wide inputs are
    about 0.3 (the network's outputs mostly inside the clip)."""
    rng = np.random.default_rng(20)
    sample = wide(rng, (64, SIZES[0]))
    weights: list[np.ndarray] = []
    biases: list[np.ndarray] = []
    for k, (i, o) in enumerate(itertools.pairwise(SIZES)):
        w = wide(rng, (o, i))
        b = rng.uniform(-0.1, 0.1, o).astype(np.float32)
        acts = ACTIVATIONS[: k + 1]
        out = reference([*weights, w], [*biases, 0 * b], acts, sample, clip=False)
        weights.append((w * np.float32(0.3 / out.std())).astype(np.float32))
        biases.append(b)
    return weights, biases


@pytest.mark.parametrize("rows", [1, 2, 3, 4, 5, 6, 9, 37, 64, 65, 150])
def test_every_row_has_the_bits_of_the_documented_order(
    network: tuple[list[np.ndarray], list[np.ndarray]], rows: int
) -> None:
    weights, biases = network
    actor = _core.LearnedActor(weights, biases, list(ACTIVATIONS))
    x = wide(np.random.default_rng(rows), (rows, SIZES[0]))
    got = actor.forward(x)
    want = reference(weights, biases, ACTIVATIONS, x)
    assert np.abs(want).min() < 0.99, "the outputs must not all be clipped"
    np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))


def test_the_check_would_see_another_order(
    network: tuple[list[np.ndarray], list[np.ndarray]],
) -> None:
    """Another order changes bits: the first layer summed by numpy's matrix product, or the
    lanes combined one after another."""
    weights, biases = network
    x = wide(np.random.default_rng(1), (37, SIZES[0]))
    want = reference(weights, biases, ACTIVATIONS, x)
    hidden = np.maximum(x @ weights[0].T + biases[0], np.float32(0.0)).astype(np.float32)
    other = reference(weights[1:], biases[1:], ACTIVATIONS[1:], hidden)
    assert not np.array_equal(other.view(np.uint32), want.view(np.uint32))
    lanes = reference(weights, biases, ACTIVATIONS, x, tree=False)
    assert not np.array_equal(lanes.view(np.uint32), want.view(np.uint32))
