"""The scripts in ``baselines/`` check what they need before doing any work: a missing extra
is one error line naming it, and nothing runs or is written. Also the error for a policy name
that no form accepts."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

import coopsearch_env
from coopsearch_env.classical import BUILTIN_POLICIES, LEARNED_POLICIES, make_policy

BASELINES = Path(__file__).resolve().parents[1] / "baselines"
if str(BASELINES) not in sys.path:
    sys.path.insert(0, str(BASELINES))


# ------------------------------------------------------------------------------ policy names
def test_the_unknown_policy_error_lists_every_accepted_form() -> None:
    env = coopsearch_env.parallel_env(n_agents=2)
    with pytest.raises(ValueError, match="unknown policy 'lawnmover'") as info:
        make_policy("lawnmover", env, 0)
    message = str(info.value)
    for name in (*BUILTIN_POLICIES, *LEARNED_POLICIES):
        assert name in message, name
    for form in (".npz actor exported by baselines/train.py", "'module:attr'", ".py file"):
        assert form in message, form
    env.close()
