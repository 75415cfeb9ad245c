"""Config loading, overrides and the errors that name the key."""

import pytest

from twist_lmo.config import ConfigError, _load_with_base, load_config


def test_override_changes_value_and_parses_yaml():
    cfg = load_config("teacher", ["env.num_envs=8", "env.commands.cruise_speed=[0.2, 0.2, 0.4]", "train.max_minutes=1.5"])
    assert cfg["env"]["num_envs"] == 8
    assert cfg["env"]["commands"]["cruise_speed"] == [0.2, 0.2, 0.4]
    assert cfg["train"]["max_minutes"] == 1.5


def test_unknown_key_names_the_key_and_suggests():
    with pytest.raises(ConfigError, match=r"unknown config key 'env.num_env'.*num_envs"):
        load_config("teacher", ["env.num_env=8"])


def test_a_file_over_its_base_adds_sections_but_no_unknown_keys_inside_them(tmp_path):
    """cfg/teacher.yaml over cfg/env.yaml: a new section is the point, a misspelt key in env's section is not."""
    good = tmp_path / "good.yaml"
    good.write_text("base: env\nenv: {num_envs: 8, rewards: {joint_power_l1: {weight: -1.0}}}\nextra: {a: 1}\n")
    cfg = _load_with_base(good)
    assert cfg["env"]["num_envs"] == 8 and cfg["extra"] == {"a": 1} and "joint_power_l1" in cfg["env"]["rewards"]
    typo = tmp_path / "typo.yaml"
    typo.write_text("base: env\nenv: {commands: {cruise_sped: [0.1, 0.1, 0.1]}}\n")
    with pytest.raises(ConfigError, match=r"typo.yaml: unknown config key 'env.commands.cruise_sped'.*cruise_speed"):
        _load_with_base(typo)


def test_adding_a_reward_term_is_one_line():
    cfg = load_config("env", ["env.rewards.joint_power_l1={weight: -2.0e-5}"])
    assert cfg["env"]["rewards"]["joint_power_l1"]["weight"] == -2e-5


def test_malformed_override():
    with pytest.raises(ConfigError, match="key.sub=value"):
        load_config("env", ["env.num_envs"])


@pytest.mark.parametrize(
    "override, message",
    [
        ("env.decimation=0", "env.decimation' must be > 0"),
        ("env.commands.height_range=[0.8, 0.6]", "empty range"),
        ("env.commands.sampler.segment_s=[3, 1]", "empty range"),
        ("env.rewards.track_foo={weight: 1}", "env.rewards.track_foo': unknown term"),
        ("env.observations.policy.foo={}", "env.observations.policy.foo': unknown observation term"),
        ("env.terminations.base_too_low={min_height: 0.4, bogus: 1}", "bogus"),
        ("env.upper_body.max_deviation.left_wrist_joint=0.1", "unknown config key 'env.upper_body.max_deviation.left_wrist_joint'"),
        ("env.mjcf=assets/nope.xml", "robot model not found"),
        ("env.short_history_length=-1", "short_history_length"),
        ("env.randomization.friction.enabled=maybe", "enabled' must be true or false"),
    ],
)
def test_bad_values_name_the_key(override, message):
    from twist_lmo.env import LmoEnv

    with pytest.raises(ConfigError, match=message):
        LmoEnv(load_config("env", ["env.threads=1", override]), num_envs=2)
