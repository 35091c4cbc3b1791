"""Bad user input to the config layer: every mistake is a ConfigError naming the dotted key and where it came from
(the file, or ``--set`` for an override), never a library traceback, and nothing runs."""
from __future__ import annotations

import math

import pytest
import yaml

from distirl.config import ConfigError, RunConfig, apply_overrides, build, load_yaml, parse_override, to_dict
from distirl.jobs.training import resolve_config
from distirl.rl.ppo import PPOConfig


def write(tmp_path, text: str | bytes, name: str = "c.yaml"):
    p = tmp_path / name
    p.write_bytes(text) if isinstance(text, bytes) else p.write_text(text)
    return p


def refused(path, overrides=(), *, match: str) -> str:
    """The ConfigError message resolving ``path`` with ``overrides`` raises; it must contain ``match``."""
    with pytest.raises(ConfigError) as info:
        resolve_config(path, list(overrides))
    msg = str(info.value)
    assert match in msg, msg
    return msg


# 1. non-finite floats


@pytest.mark.parametrize("section, key, value", [
    ("ppo", "lr", ".nan"), ("ppo", "lr", ".inf"), ("ppo", "clip", ".nan"), ("ppo", "lr", "-.inf"),
    ("run", "max_wall_s", ".nan"), ("run", "max_wall_s", ".inf"), ("eval", "target_return", ".nan"),
    ("eval", "target_return", "-.inf"),
    ("ppo", "lr", "nan"), ("ppo", "lr", "1e400"), ("ppo", "lr", "'-Infinity'"),    # strings float() reads
    ("ppo", "lr", "1" + "0" * 400),                                                 # an int no float holds
])
def test_non_finite_floats_are_refused_naming_key_and_file(tmp_path, section, key, value):
    p = write(tmp_path, f"job: ppo\n{section}:\n  {key}: {value}\n")
    msg = refused(p, match=f"{section}.{key}")
    assert str(p) in msg and "a finite number" in msg


def test_non_finite_float_from_set_names_the_override(tmp_path):
    p = write(tmp_path, "job: ppo\n")
    msg = refused(p, ["ppo.lr=.nan"], match="ppo.lr")
    assert "--set ppo.lr=.nan" in msg


def test_a_float_whose_default_is_inf_accepts_inf_and_written_configs_load_back(tmp_path):
    p = write(tmp_path, "job: ppo\neval:\n  target_return: .inf\n")
    assert resolve_config(p)[1].eval.target_return == math.inf
    _, cfg = resolve_config(write(tmp_path, "job: ppo\n", "d.yaml"))      # run folders write to_dict(cfg)
    assert cfg.eval.target_return == math.inf
    again = resolve_config(write(tmp_path, yaml.safe_dump(to_dict(cfg)), "config.yaml"))[1]
    assert again == cfg


@pytest.mark.parametrize("value", [-1, -0.5])
def test_negative_max_wall_s_is_refused(tmp_path, value):
    p = write(tmp_path, f"job: ppo\nrun:\n  max_wall_s: {value}\n")
    msg = refused(p, match="run.max_wall_s")
    assert str(p) in msg
    with pytest.raises(ConfigError, match="run.max_wall_s"):
        RunConfig(max_wall_s=math.nan)


# 2. seeds


@pytest.mark.parametrize("seed", [-5, -1, 2**31, 2**32, 10**23])
def test_seed_out_of_range_is_refused(tmp_path, seed):
    p = write(tmp_path, f"job: ppo\nrun:\n  seed: {seed}\n")
    assert str(p) in refused(p, match="run.seed")
    assert f"--set run.seed={seed}" in refused(write(tmp_path, "job: ppo\n", "d.yaml"), [f"run.seed={seed}"],
                                               match="run.seed")


def test_largest_seed_is_accepted(tmp_path):
    assert resolve_config(write(tmp_path, "job: ppo\n"), [f"run.seed={2**31 - 1}"])[1].run.seed == 2**31 - 1


# 3. PPO's gradient clip


@pytest.mark.parametrize("value", [-1, 0, ".nan", ".inf"])
def test_ppo_max_grad_norm_must_be_positive(tmp_path, value):
    p = write(tmp_path, f"job: ppo\nppo:\n  max_grad_norm: {value}\n")
    assert str(p) in refused(p, match="ppo.max_grad_norm")


def test_ppo_config_refuses_bad_clip_directly():
    for bad in (dict(max_grad_norm=0.0), dict(max_grad_norm=-1.0), dict(lr=math.nan), dict(clip=math.nan)):
        with pytest.raises(ValueError):
            PPOConfig(**bad)
    assert PPOConfig(max_grad_norm=1e9).max_grad_norm == 1e9


# 4. YAML files


def test_duplicate_top_level_section_is_refused(tmp_path):
    p = write(tmp_path, "job: ppo\nppo:\n  lr: 0.1\nrun:\n  seed: 1\nppo:\n  epochs: 2\n")
    msg = refused(p, match="duplicate key 'ppo'")
    assert str(p) in msg and "line 6" in msg


def test_duplicate_nested_key_names_the_dotted_key(tmp_path):
    p = write(tmp_path, "job: ppo\nenv:\n  kwargs:\n    a: 1\n    a: 2\n")
    with pytest.raises(ConfigError, match="duplicate key 'env.kwargs.a'") as info:
        load_yaml(p)
    assert str(p) in str(info.value)


def test_merge_keys_are_not_duplicates(tmp_path):
    p = write(tmp_path, "base: &b {a: 1, b: 2}\nx:\n  <<: *b\n  a: 3\n")
    assert load_yaml(p)["x"] == {"a": 3, "b": 2}


def test_python_tags_are_refused(tmp_path):
    p = write(tmp_path, "job: ppo\nrun: !!python/object/apply:os.getcwd []\n")
    assert str(p) in refused(p, match="not valid YAML")


def test_binary_file_is_refused_naming_the_file(tmp_path):
    p = write(tmp_path, b"\x89PNG\r\n\x1a\n\x00\xff\xfe")
    assert str(p) in refused(p, match="not")


@pytest.mark.parametrize("text", ["0", "[]", "[job, ppo]", "'job: ppo'", "false"])
def test_top_level_must_be_a_mapping(tmp_path, text):
    p = write(tmp_path, text + "\n")
    msg = refused(p, match="must be a mapping")
    assert str(p) in msg and "missing" not in msg


def test_sweep_files_get_the_duplicate_check(tmp_path):
    from distirl.actors.sweep import SweepConfig

    p = write(tmp_path, "name: s\nbase: configs/cartpole_ppo.yaml\nparams:\n  run.seed: [0]\n"
                        "params:\n  run.seed: [1]\n")
    with pytest.raises(ConfigError, match="duplicate key 'params'"):
        build(SweepConfig, load_yaml(p), source=str(p))


# 5. --set


@pytest.mark.parametrize("text", ["ppo.epochs=[1", "ppo.epochs={a: 1", "run.name=!!python/object:os.system x",
                                  "ppo.epochs=!!python/object/apply:os.getcwd []", "env.kwargs={a: 1, a: 2}"])
def test_override_values_that_are_not_safe_yaml_name_the_override(text):
    with pytest.raises(ConfigError) as info:
        parse_override(text)
    assert f"--set {text}" in str(info.value)


@pytest.mark.parametrize("text", ["a.b..c=1", ".x=1", "x.=1", "..=1", "a..=2"])
def test_empty_key_components_are_refused(text):
    with pytest.raises(ConfigError, match="empty"):
        parse_override(text)


def test_unknown_key_from_set_blames_the_override_not_the_file(tmp_path):
    p = write(tmp_path, "job: ppo\n")
    msg = refused(p, ["ppo.bogus=1"], match="unknown key 'ppo.bogus'")
    assert "--set ppo.bogus=1" in msg and str(p) not in msg
    msg = refused(p, ["bogus.x=1"], match="unknown key 'bogus'")
    assert "--set bogus.x=1" in msg
    msg = refused(p, ["ppo.epochs=many"], match="ppo.epochs")
    assert "--set ppo.epochs=many" in msg


def test_unknown_key_in_the_file_still_blames_the_file(tmp_path):
    p = write(tmp_path, "job: ppo\nppo:\n  bogus: 1\n")
    msg = refused(p, ["ppo.lr=0.1"], match="unknown key 'ppo.bogus'")
    assert str(p) in msg and "--set" not in msg


def test_setting_a_section_to_a_mapping_merges_into_it(tmp_path):
    p = write(tmp_path, "job: ppo\nrun:\n  name: keep\n  seed: 4\n")
    _, cfg = resolve_config(p, ["run={}"])
    assert (cfg.run.name, cfg.run.seed) == ("keep", 4)
    _, cfg = resolve_config(p, ["run={seed: 9}"])
    assert (cfg.run.name, cfg.run.seed) == ("keep", 9)
    assert "--set run={bogus: 1}" in refused(p, ["run={bogus: 1}"], match="unknown key 'run.bogus'")
    data = apply_overrides({"run": {"seed": 1, "name": "a"}, "env": {"kwargs": {"a": 1}}},
                           ["run={seed: 2}", "env={kwargs: {b: 2}}"])
    assert data == {"run": {"seed": 2, "name": "a"}, "env": {"kwargs": {"a": 1, "b": 2}}}
    assert type(to_dict(data)["run"]) is dict
