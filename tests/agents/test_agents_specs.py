"""Policy specs: parsing, list splitting on the command line, the VecNormalize file that belongs to a model."""

from __future__ import annotations

import pytest

import baselines
from agents.policies import ALGOS, parse_policy_spec, split_policy_list, vecnormalize_path


@pytest.mark.parametrize("text, expected", [
    ("active-sfm,constant-velocity,random", ["active-sfm", "constant-velocity", "random"]),
    ("active-sfm,ibvs:interaction=mean,depth=true", ["active-sfm", "ibvs:interaction=mean,depth=true"]),
    ("ibvs:interaction=mean,gain=0.5,pbvs:pose=true,random", ["ibvs:interaction=mean,gain=0.5", "pbvs:pose=true",
                                                              "random"]),
    ("ibvs:interaction=mean,gain=(4,0.4,30);pbvs", ["ibvs:interaction=mean,gain=(4,0.4,30)", "pbvs"]),
    ("ppo:runs/a/model.zip;random", ["ppo:runs/a/model.zip", "random"]),
    (" random ; ;active-sfm ", ["random", "active-sfm"]),
])
def test_split_policy_list(text, expected):
    assert split_policy_list(text) == expected


def test_parse_model_and_baseline_specs():
    m = parse_policy_spec("PPO:runs/x/model.zip")
    assert (m.kind, m.name, m.path) == ("model", "ppo", "runs/x/model.zip")
    b = parse_policy_spec("ibvs:interaction=mean,gain=0.5")
    assert (b.kind, b.name, b.kwargs) == ("baseline", "ibvs", {"interaction": "mean", "gain": 0.5})


@pytest.mark.parametrize("spec, needle", [("nope", "unknown policy 'nope'"), ("ppo", "ppo:<path"), ("sac:", "sac:"),
                                          ("", "non-empty"), ("ibvs:gain", "key=value")])
def test_bad_specs_name_the_valid_choices(spec, needle):
    with pytest.raises(ValueError, match=needle) as err:
        parse_policy_spec(spec)
    if "unknown" in needle:
        for name in (*baselines.BASELINES, *ALGOS):
            assert name in str(err.value)


def test_vecnormalize_path_follows_the_checkpoint_naming(tmp_path):
    (tmp_path / "model.zip").write_bytes(b"")
    assert vecnormalize_path(tmp_path / "model.zip") is None
    (tmp_path / "vecnormalize.pkl").write_bytes(b"")
    assert vecnormalize_path(tmp_path / "model.zip") == tmp_path / "vecnormalize.pkl"
    ck = tmp_path / "checkpoints"
    ck.mkdir()
    (ck / "model_2048_steps.zip").write_bytes(b"")
    assert vecnormalize_path(ck / "model_2048_steps.zip") is None  # never another checkpoint's statistics
    (ck / "model_vecnormalize_2048_steps.pkl").write_bytes(b"")
    assert vecnormalize_path(ck / "model_2048_steps.zip") == ck / "model_vecnormalize_2048_steps.pkl"
