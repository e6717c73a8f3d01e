"""The CLI's options: ``train``'s are made from TrainConfig, and bad values end in one ``error:`` line."""

from __future__ import annotations

from dataclasses import MISSING, fields

import pytest

from sb3_rank2reward.cli import build_parser, main
from sb3_rank2reward.cli.options import param_help, settings_from_args
from sb3_rank2reward.fit_config import FitConfig
from sb3_rank2reward.training import TrainConfig


def test_every_train_setting_is_an_option_with_the_dataclass_default_and_help():
    args = build_parser().parse_args(["train", "--env", "reach-v3", "--out", "run", "--ranker", "r"])
    config = settings_from_args(TrainConfig, args)
    for f in fields(TrainConfig):
        if f.default is not MISSING and f.name != "ranker":
            assert getattr(config, f.name) == f.default, f.name
    assert config.net_arch == [256, 256] and config.verbose == 1
    helps = param_help(TrainConfig)
    assert set(helps) == {f.name for f in fields(TrainConfig)}
    assert "FixedHorizon. Without it" in helps["fixed_horizon"]  # a role inside a continued line is kept


def test_every_fit_setting_is_a_fit_ranker_option_with_the_dataclass_default():
    args = build_parser().parse_args(["fit-ranker", "videos", "--out", "r"])
    assert settings_from_args(FitConfig, args) == FitConfig()
    assert set(param_help(FitConfig)) == {f.name for f in fields(FitConfig)}
    args = build_parser().parse_args(["fit-ranker", "videos", "--out", "r", "--steps", "20", "--lr", "3e-4",
                                      "--no-mixup", "--hidden-sizes", "64", "32", "--goal", "last-frame",
                                      "--random-shift", "2", "--workers", "0", "--val-fraction", "0.25"])
    assert settings_from_args(FitConfig, args) == FitConfig(
        n_steps=20, learning_rate=3e-4, use_mixup=False, hidden_sizes=(64, 32), goal="last-frame", random_shift=2,
        workers=0, val_fraction=0.25)
    help_text = build_parser()._subparsers._group_actions[0].choices["fit-ranker"].format_help()
    assert help_text.count("frame store and torchrun") == 1, "the store's options in one help section"


def test_fit_settings_given_as_keywords_override_the_config_and_unknown_ones_are_named():
    config = FitConfig(n_steps=300, seed=2)
    from sb3_rank2reward.fit_config import fit_config
    assert fit_config(config, {"n_steps": 40}) == FitConfig(n_steps=40, seed=2)
    assert fit_config(None, {}) == FitConfig()
    with pytest.raises(TypeError, match="not fit settings: steps"):
        fit_config(config, {"steps": 40})


def test_train_options_reach_the_config():
    args = build_parser().parse_args(["train", "--env", "Pendulum-v1", "--out", "run", "--ranker", "r", "--lr", "1e-3",
                                      "--net-arch", "64", "64", "--disc-mixup", "--method", "gail",
                                      "--buffer-size", "500", "--disc-policy-window", "5000"])
    config = settings_from_args(TrainConfig, args)
    assert (config.learning_rate, config.net_arch, config.disc_mixup, config.method, config.buffer_size,
            config.disc_policy_window) == (1e-3, [64, 64], True, "gail", 500, 5000)


@pytest.mark.parametrize("argv, message", [
    (["fit-ranker", "{tmp}/clip", "--out", "{tmp}/r", "--every", "0"], "every must be >= 1"),
    (["train", "--env", "Pendulum-v1", "--out", "{tmp}/run", "--method", "env", "--steps", "0"],
     "steps must be positive"),
    (["train", "--env", "Pendulum-v1", "--out", "{tmp}/run", "--ranker", "{tmp}", "--disc-policy-window", "100"],
     "--disc-policy-window must be at least disc_batch_size (256), not 100"),
    *[(["train", "--env", "CartPole-v1", "--out", "{tmp}/run", "--method", "env", "--algo", algo, "--steps", "200"],
       f"--algo {algo} needs continuous actions (a Box action space), but CartPole-v1 has Discrete(2): --algo ppo")
      for algo in ("sac", "td3", "tqc")],
])
def test_bad_option_values_end_in_one_error_line(tmp_path, capsys, argv, message):
    (tmp_path / "clip").mkdir()
    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error:" in err[0] and message in err[0], err
    assert not (tmp_path / "run").exists()


def test_ppo_and_continuous_envs_pass_the_action_space_check():
    from sb3_rank2reward.training.envs import check_action_space

    check_action_space("CartPole-v1", "ppo")
    check_action_space("Pendulum-v1", "sac")
