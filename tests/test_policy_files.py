"""Policy files are untrusted input: every bad ``.npz`` given to ``load_weights``,
``LearnedPolicy`` or ``make_policy`` is a ValueError at load that names the file and what is
wrong with it, read with bounded memory (each member's header is checked before its data).

The files are crafted here: from a valid export with members changed (``np.savez``), or
written byte by byte (:func:`zip_file`) where numpy would not write them.
"""

from __future__ import annotations

import io
import json
import struct
import tracemalloc
import zlib
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers import random_actor

import coopsearch_env
from coopsearch_env import learned
from coopsearch_env.learned import LearnedPolicy, LearnedWeights, ObsLayout, load_weights
from coopsearch_env.policies import make_policy

OBS_DIM = 269


def synthetic(normalise: bool = True) -> LearnedWeights:
    return random_actor(
        [OBS_DIM, 16, 16, 2],
        ("tanh", "tanh", "identity"),
        "control",
        var_range=(0.01, 1.0) if normalise else None,
        metadata={"command": "synthetic"},
    )


@pytest.fixture(scope="module")
def members(tmp_path_factory: pytest.TempPathFactory) -> dict[str, np.ndarray]:
    """The arrays of a valid export (normalised, 3 layers)."""
    path = tmp_path_factory.mktemp("good") / "good.npz"
    learned.save_weights(path, synthetic())
    with np.load(path, allow_pickle=False) as data:
        return {key: data[key] for key in data.files}


def policy_file(path: Path, base: dict[str, np.ndarray], **changes: Any) -> Path:
    """``base`` with members replaced (``None``: removed), written with ``np.savez``."""
    arrays = {**base, **changes}
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})
    return path


def npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def npy_header(descr: str, shape: tuple[int, ...]) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buffer, {"descr": descr, "fortran_order": False, "shape": shape}
    )
    return buffer.getvalue()  # the magic string, the version and the header


def zip_file(path: Path, entries: list[tuple[str, bytes, int, int, int]]) -> Path:
    """A zip written byte by byte: ``(name, data as stored, method (0 stored, 8 deflated),
    crc32 of the content, content size)`` per member."""
    out, central = bytearray(), bytearray()
    for name, data, method, crc, size in entries:
        offset, raw = len(out), name.encode()
        out += struct.pack(
            "<IHHHHHIIIHH", 0x04034B50, 20, 0, method, 0, 0x21, crc, len(data), size, len(raw), 0
        )
        out += raw + data
        central += struct.pack(
            "<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, method, 0, 0x21, crc, len(data), size,
            len(raw), 0, 0, 0, 0, 0, offset,
        ) + raw  # fmt: skip
    start = len(out)
    out += central
    count = len(entries)
    out += struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, count, count, len(central), start, 0)
    path.write_bytes(bytes(out))
    return path


def stored(name: str, content: bytes) -> tuple[str, bytes, int, int, int]:
    return name, content, 0, zlib.crc32(content), len(content)


def stored_members(base: dict[str, np.ndarray], **changes: bytes) -> list[Any]:
    """Every member of ``base`` stored as numpy writes it, those in ``changes`` as given."""
    contents = {f"{k}.npy": npy(v) for k, v in base.items()}
    contents.update({f"{k}.npy": v for k, v in changes.items()})
    return [stored(name, content) for name, content in contents.items()]


def refused(path: Path, *words: str) -> str:
    """Loading ``path`` is a ValueError naming the file and saying ``words``."""
    learned._LOADED.clear()
    with pytest.raises(ValueError, match=r"^policy file ") as info:
        load_weights(path)
    message = str(info.value)
    assert str(path) in message, message
    for word in words:
        assert word in message, (word, message)
    return message


# --------------------------------------------------------------------------- values
@pytest.mark.parametrize(
    ("member", "at", "value", "words"),
    [
        ("weight_0", (3, 5), np.nan, ["layer 0: weight entry (3, 5) is NaN", "must be finite"]),
        ("weight_1", (3, 5), np.inf, ["layer 1: weight entry (3, 5) is inf"]),
        ("weight_2", (1, 5), -3e6, ["layer 2: weight entry (1, 5) is -3000000", "at most 1e6"]),
        ("bias_1", 3, 1e300, ["bias_1 entry (3,) is 1e+300, beyond float32"]),
        ("bias_0", 3, np.nan, ["layer 0: bias entry 3 is NaN"]),
        ("obs_mean", 3, np.nan, ["obs_mean entry 3 is NaN"]),
        ("obs_mean", 3, 1e7, ["obs_mean entry 3 is 10000000", "at most 1e6"]),
        ("obs_var", 3, -1.0, ["obs_var entry 3 is -1", "finite and >= 0"]),
        ("obs_var", 3, np.inf, ["obs_var entry 3 is inf"]),
    ],
)
def test_non_finite_huge_or_negative_values_are_refused(
    tmp_path: Path,
    members: dict[str, np.ndarray],
    member: str,
    at: Any,
    value: float,
    words: list[str],
) -> None:
    array = members[member].astype(np.float64)  # float64: 1e300 fits, and is cast on load
    array[at] = value
    refused(policy_file(tmp_path / "bad.npz", members, **{member: array}), *words)


@pytest.mark.parametrize(
    ("member", "value", "words"),
    [
        ("obs_clip", np.nan, ["obs_clip NaN; allowed: finite, in (0, 1e6]"]),
        ("obs_clip", 0.0, ["obs_clip 0;"]),
        ("obs_clip", -5.0, ["obs_clip -5;"]),
        ("obs_clip", np.inf, ["obs_clip inf;"]),
        ("obs_epsilon", -1.0, ["obs_epsilon -1; allowed: finite, >= 0"]),
        ("obs_epsilon", np.nan, ["obs_epsilon NaN"]),
        ("n_layers", 0, ["n_layers 0; allowed: 1 to 64"]),
        ("n_layers", 10**6, ["n_layers 1000000; allowed: 1 to 64"]),
        ("n_layers", 2.5, ["n_layers must be an integer"]),
        ("n_layers", 4, ["no 'weight_3' entry"]),
    ],
)
def test_bad_scalars_are_refused(
    tmp_path: Path, members: dict[str, np.ndarray], member: str, value: Any, words: list[str]
) -> None:
    refused(policy_file(tmp_path / "bad.npz", members, **{member: np.array(value)}), *words)


def test_a_zero_variance_without_epsilon_is_refused(
    tmp_path: Path, members: dict[str, np.ndarray]
) -> None:
    var = members["obs_var"].copy()
    var[7] = 0.0
    path = policy_file(tmp_path / "bad.npz", members, obs_var=var, obs_epsilon=np.array(0.0))
    refused(path, "obs_var entry 7 is 0 and obs_epsilon 0", "not finite")


# --------------------------------------------------------------------------- dtypes and shapes
@pytest.mark.parametrize(
    ("dtype", "word"),
    [
        (np.complex64, "complex64"),
        (np.complex128, "complex128"),
        (np.int32, "int32"),
        (np.bool_, "bool"),
        (np.uint8, "uint8"),
    ],
)
def test_non_float_weights_are_refused_not_cast(
    tmp_path: Path, members: dict[str, np.ndarray], dtype: Any, word: str
) -> None:
    weight = members["weight_0"].astype(dtype)
    path = policy_file(tmp_path / "bad.npz", members, weight_0=weight)
    refused(path, f"weight_0 has dtype {word}", "are not cast")


def test_float16_and_float64_weights_load_as_float32(
    tmp_path: Path, members: dict[str, np.ndarray]
) -> None:
    path = policy_file(
        tmp_path / "wide.npz",
        members,
        weight_0=members["weight_0"].astype(np.float64),
        bias_0=members["bias_0"].astype(np.float16),
    )
    weights = load_weights(path)
    assert weights.weights[0].dtype == np.float32 and weights.biases[0].dtype == np.float32
    np.testing.assert_array_equal(weights.weights[0], members["weight_0"])


@pytest.mark.parametrize(
    ("member", "shape", "words"),
    [
        ("weight_0", (16 * 269,), ["weight_0 has shape (4304,); allowed: 2 dimensions"]),
        ("weight_0", (16, 269, 1), ["weight_0 has shape (16, 269, 1)"]),
        ("bias_0", (16, 1), ["bias_0 has shape (16, 1); allowed: 1 dimension"]),
        ("weight_1", (0, 16), ["weight_1 has shape (0, 16)"]),
        ("obs_mean", (269, 1), ["obs_mean has shape (269, 1)"]),
    ],
)
def test_wrong_dimensions_are_refused(
    tmp_path: Path,
    members: dict[str, np.ndarray],
    member: str,
    shape: tuple[int, ...],
    words: list[str],
) -> None:
    array = np.resize(members[member], shape)
    refused(policy_file(tmp_path / "bad.npz", members, **{member: array}), *words)


def test_layers_that_do_not_fit_are_named_with_the_file(
    tmp_path: Path, members: dict[str, np.ndarray]
) -> None:
    path = policy_file(tmp_path / "bad.npz", members, bias_0=np.zeros(7, np.float32))
    refused(path, "layer 0: weight (16, 269) and bias (7,) do not fit")
    path = policy_file(tmp_path / "chain.npz", members, weight_1=np.zeros((16, 9), np.float32))
    refused(path, "layer 1 takes 9 inputs, layer 0 gives 16")
    path = policy_file(tmp_path / "norm.npz", members, obs_var=np.ones(30, np.float32))
    refused(path, "obs_mean has 269 entries, obs_var 30")


@pytest.mark.parametrize(
    ("member", "value", "words"),
    [
        ("activations", json.dumps(["tanh", "sigmoid", "identity"]), ["activation 'sigmoid'"]),
        ("activations", "[tanh", ["activations is not valid JSON"]),
        ("activations", json.dumps({"a": 1}), ["activations must be a JSON list of names"]),
        ("metadata", "[1, 2]", ["metadata must be a JSON object"]),
        ("metadata", "[" * 100000, ["metadata is not valid JSON"]),
        ("action_mode", "discrete", ["action_mode 'discrete'"]),
        ("format", "something-else", ["not an exported coopsearch policy"]),
        ("features", "fancy", ["features 'fancy'"]),
    ],
)
def test_bad_text_members_are_refused(
    tmp_path: Path, members: dict[str, np.ndarray], member: str, value: str, words: list[str]
) -> None:
    refused(policy_file(tmp_path / "bad.npz", members, **{member: np.array(value)}), *words)


def test_bad_feature_layouts_are_refused(tmp_path: Path, members: dict[str, np.ndarray]) -> None:
    layout = ObsLayout.from_config(coopsearch_env.CoopSearchConfig())
    fields = {**layout.__dict__}
    fields = {k: v for k, v in fields.items() if not k.startswith("_")}
    for change, words in (
        ({"width": -100.0}, ["feature layout width -100"]),
        ({"nx": -3}, ["feature layout nx -3"]),
        ({"colour": "red"}, ["feature_layout", "colour"]),
    ):
        text = np.array(json.dumps({**fields, **change}))
        path = policy_file(tmp_path / "bad.npz", members, feature_layout=text)
        refused(path, *words)
    # a layout whose observation is not the network's
    other = np.array(json.dumps({**fields, "nx": 10}))
    path = policy_file(
        tmp_path / "other.npz", members, features=np.array("egocentric"), feature_layout=other
    )
    refused(path, "the network takes 269 inputs")


def test_text_members_that_are_not_text_are_refused(
    tmp_path: Path, members: dict[str, np.ndarray]
) -> None:
    path = policy_file(tmp_path / "bad.npz", members, action_mode=np.zeros(3))
    refused(path, "action_mode must be a text")
    entries = stored_members(members, metadata=npy_header("<U10000000", ()) + b"x" * 64)
    refused(zip_file(tmp_path / "big.npz", entries), "metadata takes 40000000 bytes")


def test_object_arrays_are_refused_before_unpickling(
    tmp_path: Path, members: dict[str, np.ndarray]
) -> None:
    buffer = io.BytesIO()
    np.save(buffer, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    entries = stored_members(members, weight_0=buffer.getvalue())
    refused(zip_file(tmp_path / "pickle.npz", entries), "weight_0 has dtype object")


# --------------------------------------------------------------------------- broken files
def test_an_empty_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "empty.npz"
    path.write_bytes(b"")
    refused(path, "the file is empty")


def test_a_truncated_file_is_refused(tmp_path: Path, members: dict[str, np.ndarray]) -> None:
    good = policy_file(tmp_path / "good.npz", members).read_bytes()
    for cut in (len(good) // 2, len(good) - 10, 100):
        path = tmp_path / f"cut{cut}.npz"
        path.write_bytes(good[:cut])
        refused(path, "not a usable exported policy", "BadZipFile")


def test_a_bad_crc_is_refused(tmp_path: Path, members: dict[str, np.ndarray]) -> None:
    entries = stored_members(members)
    name, data, method, crc, size = next(e for e in entries if e[0] == "weight_0.npy")
    entries = [e if e[0] != name else (name, data, method, crc ^ 1, size) for e in entries]
    refused(zip_file(tmp_path / "crc.npz", entries), "BadZipFile", "CRC")
    # or its data changed under the same CRC
    path = policy_file(tmp_path / "flip.npz", members)
    raw = bytearray(path.read_bytes())
    at = raw.index(npy(members["weight_0"])[:200]) + 150
    raw[at] ^= 0xFF
    path.write_bytes(bytes(raw))
    refused(path, "BadZipFile", "CRC")


def test_a_member_shorter_or_longer_than_its_header_is_refused(
    tmp_path: Path, members: dict[str, np.ndarray]
) -> None:
    short = npy(members["bias_0"])[:-8]
    refused(
        zip_file(tmp_path / "s.npz", stored_members(members, bias_0=short)), "bias_0 is truncated"
    )
    long = npy(members["bias_0"]) + b"\x00" * 4096
    path = zip_file(tmp_path / "l.npz", stored_members(members, bias_0=long))
    refused(path, "bias_0 holds more data than its header declares")


@pytest.mark.parametrize(
    ("member", "header", "words"),
    [
        ("bias_0", ("<f4", (10**13,)), ["bias_0 has shape (10000000000000,)"]),
        ("weight_0", ("<f8", (3162278, 3162278)), ["weight_0 has shape (3162278, 3162278)"]),
        (
            "weight_0",
            ("<f4", (4096, 4096)),
            ["declare 16777538 weights and biases", "at most 8388608"],
        ),
    ],
)
def test_huge_declared_arrays_are_refused_before_reading(
    tmp_path: Path, members: dict[str, np.ndarray], member: str, header: Any, words: list[str]
) -> None:
    content = npy_header(*header) + b"\x00" * 1024
    path = zip_file(tmp_path / "huge.npz", stored_members(members, **{member: content}))
    refused(path, *words)


def test_a_small_file_that_inflates_to_a_gibibyte_is_refused_without_inflating(
    tmp_path: Path, members: dict[str, np.ndarray]
) -> None:
    """weight_0 declares (16384, 16384) float32, 1 GiB of zeros deflated into about a
    megabyte (the deflate stream of 1 MiB of zeros repeated, each ending a block)."""
    header = npy_header("<f4", (16384, 16384))
    packer = zlib.compressobj(9, zlib.DEFLATED, -15)
    chunk = bytes(1 << 20)
    first = packer.compress(header) + packer.flush(zlib.Z_FULL_FLUSH)
    zeros = zlib.compressobj(9, zlib.DEFLATED, -15)
    block = zeros.compress(chunk) + zeros.flush(zlib.Z_FULL_FLUSH)
    data = first + block * 1024 + b"\x03\x00"  # an empty final block
    crc = zlib.crc32(header)
    for _ in range(1024):
        crc = zlib.crc32(chunk, crc)
    size = len(header) + 1024 * len(chunk)
    entries = [e for e in stored_members(members) if e[0] != "weight_0.npy"]
    entries.append(("weight_0.npy", data, 8, crc, size))
    path = zip_file(tmp_path / "bomb.npz", entries)
    assert path.stat().st_size < 2 * 2**20 and size > 2**30
    tracemalloc.start()
    try:
        refused(path, "weight_0 has shape (16384, 16384)", "1 to 4096")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 50 * 2**20, f"peak {peak / 2**20:.1f} MiB"


def test_a_zip_listing_too_many_members_is_refused(
    tmp_path: Path, members: dict[str, np.ndarray]
) -> None:
    entries = stored_members(members) + [stored(f"pad_{k}.npy", b"") for k in range(1000)]
    path = zip_file(tmp_path / "many.npz", entries)
    refused(path, f"lists {len(entries)} members", "at most 160")


def test_a_zip_directory_declared_huge_is_refused_before_reading_it(
    tmp_path: Path, members: dict[str, np.ndarray]
) -> None:
    """zipfile reads the whole directory (the list of members) in one read of the size the
    end record declares: 32 MiB of padding declared part of it is refused unread."""
    data = policy_file(tmp_path / "good.npz", members).read_bytes()
    end = data.rindex(b"PK\x05\x06")
    size, start = struct.unpack_from("<II", data, end + 12)
    padding = b"\x00" * (32 * 2**20)
    record = bytearray(data[end:])
    struct.pack_into("<I", record, 12, size + len(padding))
    path = tmp_path / "directory.npz"
    path.write_bytes(data[:start] + padding + data[start:end] + bytes(record))
    tracemalloc.start()
    try:
        refused(path, f"its zip directory takes {size + len(padding)} bytes", "at most 1048576")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 8 * 2**20, f"peak {peak / 2**20:.1f} MiB"


def test_files_that_are_not_zips_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "text.npz"
    path.write_text("weights: none\n" * 100)
    refused(path, "not a usable exported policy")
    npy_only = tmp_path / "array.npz"
    np.save(npy_only, np.zeros(3))  # a .npy under an .npz name
    (tmp_path / "array.npz.npy").rename(npy_only)
    refused(npy_only, "not a usable exported policy")


# --------------------------------------------------------------------------- every route
def test_make_policy_and_learned_policy_name_the_file(
    tmp_path: Path, members: dict[str, np.ndarray]
) -> None:
    weight = members["weight_0"].copy()
    weight[0, 0] = np.nan
    path = policy_file(tmp_path / "nan.npz", members, weight_0=weight)
    env = coopsearch_env.parallel_env(action_mode="discrete")
    for build in (
        lambda: make_policy(str(path), env, seed=0),
        lambda: LearnedPolicy(env, weights=str(path)),
        lambda: LearnedPolicy(env, weights=path),
    ):
        learned._LOADED.clear()
        with pytest.raises(ValueError, match="weight entry \\(0, 0\\) is NaN") as info:
            build()
        assert str(path) in str(info.value)


def test_a_valid_file_still_loads_and_acts(tmp_path: Path, members: dict[str, np.ndarray]) -> None:
    path = policy_file(tmp_path / "good.npz", members)
    weights = load_weights(path)
    obs = np.zeros((3, OBS_DIM), np.float32)
    np.testing.assert_array_equal(weights.forward(obs), synthetic().forward(obs))


def test_weights_built_in_python_are_checked_too() -> None:
    good = synthetic()
    bad = good.weights[0].astype(np.complex64)
    with pytest.raises(ValueError, match="weights\\[0\\] has dtype complex64"):
        replace(good, weights=(bad, *good.weights[1:]))
    nan = good.weights[1].copy()
    nan[2, 3] = np.nan
    with pytest.raises(ValueError, match="layer 1: weight entry \\(2, 3\\) is NaN"):
        replace(good, weights=(good.weights[0], nan, good.weights[2]))
    with pytest.raises(ValueError, match="obs_clip NaN"):
        replace(good, obs_clip=float("nan"))
