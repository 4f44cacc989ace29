"""The zoo: hyperparameter files, rl_zoo3 training, enjoy, plot, tune and benchmark helpers."""

from __future__ import annotations

import csv
import os
import shutil
import sys
from pathlib import Path

import graphmarl_envs  # noqa: F401  (registers the gymnasium ids)
import gymnasium as gym
import numpy as np
import optuna
import pytest
from graphmarl_envs.combat.maps import MAPS

from sb3_graphmarl.maddpg import MADDPG
from sb3_graphmarl.mahgac import MultiAgentSoftAC
from sb3_graphmarl.zoo import benchmark
from sb3_graphmarl.zoo.benchmark import SUITES, Suite, markdown_table, run_commands, run_suite
from sb3_graphmarl.zoo.config import check_hyperparams, evaluate_kwargs_string, expand_profile, load_hyperparams
from sb3_graphmarl.zoo.enjoy import enjoy_command
from sb3_graphmarl.zoo.plot import (
    aggregate_metrics,
    curve_table,
    load_run,
    load_runs,
    mean_and_ci,
    plot_learning_curves,
)
from sb3_graphmarl.zoo.registration import (
    MERGED_POLICY_KWARGS,
    SHARED_LAYOUT_ALGOS,
    ZOO_ALGOS,
    ZOO_CONVERTERS,
    convert_params,
    hyperparams_file,
    make_sampler,
    merge_policy_kwargs,
)
from sb3_graphmarl.zoo.train import split_workers, train_command, tune_command, with_defaults, worker_argv

TINY_ENV = "graphmarl/Combat-3m-v0"
MPE_TASKS = ("CooperativeNavigation", "LinearFormation", "PolygonFormation", "ConfrontingPursuit")
#: The algorithms of the joint layout (they also cover the combat maps).
JOINT_ALGOS = sorted(set(ZOO_ALGOS) - SHARED_LAYOUT_ALGOS)
# A few hundred steps with updates from the second episode on, one evaluation at the end.
# One world: the combat entries' pymarl2 profile runs 8, which would change the step counts asserted below.
TINY_TRAIN = [
    "-n", "300", "--eval-freq", "1000", "--eval-episodes", "2", "--n-eval-envs", "2",
    "-params", "batch_size:2", "n_envs:1",
]


# ---------------------------------------------------------------------------------------- layouts
def test_each_algorithm_class_declares_the_layout_the_zoo_builds_for_it():
    from sb3_graphmarl.common.joint_off_policy import JOINT_LAYOUT, SHARED_LAYOUT, JointOffPolicyAlgorithm
    from sb3_graphmarl.zoo.registration import algorithm_layout

    for algo, algorithm in ZOO_ALGOS.items():
        assert algorithm_layout(algo) == algorithm.layout
        # The team learners share one base, which declares the joint layout; PPO declares the shared one.
        assert algorithm.layout == (JOINT_LAYOUT if issubclass(algorithm, JointOffPolicyAlgorithm) else SHARED_LAYOUT)
    assert SHARED_LAYOUT_ALGOS == {"ppo_hgat", "ppo_mlp"}


# ------------------------------------------------------------------------------ hyperparameter files
@pytest.mark.parametrize("algo", sorted(ZOO_ALGOS))
def test_hyperparameter_file_covers_every_map_and_every_key_is_real(algo):
    entries = load_hyperparams(algo)
    assert hyperparams_file(algo).name == f"{algo}.yml"
    # The shared-layout entries differ in their layout options per env family: no default to fall back on.
    assert ("default" in entries) == (algo not in SHARED_LAYOUT_ALGOS)
    for map_name in MAPS:
        assert f"graphmarl/Combat-{map_name}-v0" in entries
    for task in MPE_TASKS:
        assert f"graphmarl/{task}-v0" in entries
    for env_id, params in entries.items():
        assert env_id == "default" or env_id in gym.registry, env_id
        assert params["n_timesteps"] > 0 and params["policy"] in ZOO_ALGOS[algo].policy_aliases
        check_hyperparams(algo, params, where=env_id)


@pytest.mark.parametrize(
    "params, culprit",
    [
        ({"lerning_rate": 1e-3}, "lerning_rate"),
        ({"policy_kwargs": "dict(hiden_dim=64)"}, "hiden_dim"),
        ({"policy_kwargs": "dict(coordination_kwargs=dict(head=4))"}, "head"),
        ({"policy_kwargs": "dict(mixer_kwargs=dict(embed=32))"}, "embed"),
        ({"policy_kwargs": "dict(mixer='qmx')"}, "qmx"),
    ],
)
def test_typos_in_hyperparameters_are_rejected_by_name(params, culprit):
    with pytest.raises(ValueError, match=culprit):
        check_hyperparams("g2acg", {"policy": "GraphPolicy", **params})


@pytest.mark.parametrize(
    "params, culprit",
    [
        ({"layout_kwargs": {"global_veiw": True}}, "global_veiw"),
        ({"policy_kwargs": "dict(features_extractor_kwargs=dict(hiden_dim=64))"}, "hiden_dim"),
        ({"policy_kwargs": "dict(critic_inpt='local')"}, "critic_inpt"),
        ({"n_step": 25}, "n_step"),
        ({"policy": "HGATPolicyy"}, "HGATPolicyy"),
    ],
)
def test_typos_in_shared_layout_hyperparameters_are_rejected_by_name(params, culprit):
    with pytest.raises(ValueError, match=culprit):
        check_hyperparams("ppo_hgat", {"policy": "HGATPolicy", **params})


@pytest.mark.parametrize("algo", sorted(SHARED_LAYOUT_ALGOS))
@pytest.mark.parametrize("map_name", sorted(MAPS))
def test_shared_layout_combat_entries_replace_unavailable_actions_and_use_one_minibatch(algo, map_name):
    params = load_hyperparams(algo)[f"graphmarl/Combat-{map_name}-v0"]
    # Stock PPO samples unavailable actions: the layout replaces them, in training and evaluation alike.
    assert params["layout_kwargs"]["invalid_action"] == "first_available"
    assert params["layout_kwargs"]["dict_obs"] == (algo == "ppo_hgat")  # HGAT splits the `obs` entry
    assert params["batch_size"] == params["n_steps"] * params["n_envs"] * MAPS[map_name].n_allies


def test_shared_layout_algorithms_refuse_an_env_without_an_entry(tmp_path):
    with pytest.raises(ValueError, match="Hyperparameters not found for ppo_hgat-CartPole-v1"):
        train_command(["--algo", "ppo_hgat", "--env", "CartPole-v1", "-f", str(tmp_path), "-n", "10"])


def test_layout_options_belong_to_the_shared_layout_algorithms_only():
    check_hyperparams("ppo_mlp", {"policy": "MlpPolicy", "layout_kwargs": {"global_view": True, "dict_obs": False}})
    with pytest.raises(ValueError, match="layout_kwargs"):
        check_hyperparams("qmix", {"policy": "GraphPolicy", "layout_kwargs": {"global_view": True}})
    with pytest.raises(ValueError, match="features_extractor_kwargs of FlattenExtractor"):
        check_hyperparams("ppo_mlp", {"policy": "MlpPolicy", "policy_kwargs": "dict(features_extractor_kwargs=dict(hidden_dim=8))"})


def test_coordination_options_are_checked_against_the_algorithms_module():
    policy_kwargs = "dict(coordination_kwargs=dict(heads=8, n_groups=3))"
    check_hyperparams("g2acg", {"policy": "GraphPolicy", "policy_kwargs": policy_kwargs})
    with pytest.raises(ValueError, match="heads"):
        check_hyperparams("dicg", {"policy": "GraphPolicy", "policy_kwargs": policy_kwargs})
    with pytest.raises(ValueError, match="coordination_kwargs"):
        check_hyperparams("mahgac", {"policy": "HGATPolicy", "policy_kwargs": policy_kwargs})


# ------------------------------------------------------------------------------ samplers / converters
@pytest.mark.parametrize("algo", sorted(ZOO_ALGOS))
def test_sampler_equals_converter_of_the_trial_params(algo):
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    trial = study.ask()
    entries = load_hyperparams(algo)
    entry = expand_profile(algo, entries.get("default", entries["graphmarl/CooperativeNavigation-v0"]))
    base = evaluate_kwargs_string(entry["policy_kwargs"])  # the file's, its profile's included
    sampled = make_sampler(algo, base)(trial, 0, 1, {})
    rebuilt = ZOO_CONVERTERS[algo](trial.params)
    assert sampled["learning_rate"] == rebuilt["learning_rate"]
    for key, value in base.items():  # options the sampler does not tune are kept from the file
        tuned = rebuilt["policy_kwargs"].get(key)
        expected = value if tuned is None else ({**value, **tuned} if key in MERGED_POLICY_KWARGS else tuned)
        assert sampled["policy_kwargs"][key] == expected, key
    check_hyperparams(algo, sampled)


def test_tuned_optimizer_replaces_the_files_optimizer_options():
    base = {"optimizer_class": "rmsprop", "optimizer_kwargs": {"alpha": 0.99}, "mixer_kwargs": {"hypernet_embed": 64}}
    merged = merge_policy_kwargs(base, {"optimizer_class": "adam", "optimizer_kwargs": {}, "mixer_kwargs": {"x": 1}})
    assert merged["optimizer_kwargs"] == {} and merged["mixer_kwargs"] == {"hypernet_embed": 64, "x": 1}
    assert base["mixer_kwargs"] == {"hypernet_embed": 64}  # the file's dict is not modified


def test_converter_maps_zero_lambda_to_one_step_targets_and_rejects_unknown_params():
    params = dict(learning_rate=1e-3, optimizer="adam", batch_size=32, td_lambda=0.0, exploration_anneal_steps=50_000,
                  target_update_interval=200, hidden_dim=64, heads=4)
    converted = convert_params(params)
    assert converted["td_lambda"] is None
    assert converted["policy_kwargs"]["coordination_kwargs"] == {"heads": 4}
    with pytest.raises(ValueError, match="bogus"):
        convert_params({**params, "bogus": 1})


# ----------------------------------------------------------------------------------- CLI plumbing
def test_cli_defaults_and_worker_arguments():
    assert with_defaults(["--eval-freq=5"], {"--eval-freq": "1", "--x": "2"}) == ["--eval-freq=5", "--x", "2"]
    assert split_workers(["--algo", "qmix", "--n-workers", "3"]) == (3, ["--algo", "qmix"])
    with pytest.raises(ValueError, match="n-workers"):
        split_workers(["--n-workers", "0"])
    assert worker_argv(["--seed", "4", "-n", "9"], 2) == ["--seed", "6", "-n", "9"]
    with pytest.raises(ValueError, match="storage"):
        tune_command(["--algo", "qmix", "--n-workers", "2"])


# ---------------------------------------------------------------------------------------- training
@pytest.fixture(scope="module")
def trained_logs(tmp_path_factory):
    """One tiny run of every algorithm through rl_zoo3's train entry point."""
    logs = tmp_path_factory.mktemp("zoo_logs")
    for algo in JOINT_ALGOS:
        extra = ["--save-freq", "150"] if algo == "qmix" else []
        train_command(["--algo", algo, "--env", TINY_ENV, "--seed", "0", "-f", str(logs), *TINY_TRAIN, *extra])
    return logs


def test_train_writes_checkpoints(trained_logs):
    run = trained_logs / "qmix" / "graphmarl-Combat-3m-v0_1"
    assert sorted(path.name for path in run.glob("rl_model_*_steps.zip")) == ["rl_model_150_steps.zip", "rl_model_300_steps.zip"]


@pytest.mark.parametrize("algo", JOINT_ALGOS)
def test_train_writes_rl_zoo_layout_with_win_rates(trained_logs, algo):
    run = trained_logs / algo / "graphmarl-Combat-3m-v0_1"
    assert (run / "graphmarl-Combat-3m-v0.zip").is_file()
    assert (run / "best_model.zip").is_file()
    assert (run / "monitor.csv").is_file()
    assert (run / "graphmarl-Combat-3m-v0" / "config.yml").is_file()
    evaluations = np.load(run / "evaluations.npz")
    # One evaluation, the final one, of a run shorter than eval_freq (the soft actor-critics and MADDPG collect
    # 8 steps at a time).
    soft_ac = issubclass(ZOO_ALGOS[algo], (MultiAgentSoftAC, MADDPG))
    assert len(evaluations["timesteps"]) == 1 and evaluations["timesteps"][0] == (304 if soft_ac else 300)
    assert evaluations["successes"].shape == (1, 2)
    assert set(np.unique(evaluations["successes"])) <= {0.0, 1.0}
    assert (run / "learning_curve.png").stat().st_size > 1000


def test_seeded_training_replays_exactly_and_prints_a_summary(trained_logs, tmp_path, capsys):
    train_command(["--algo", "qmix", "--env", TINY_ENV, "--seed", "0", "-f", str(tmp_path), *TINY_TRAIN])
    out = capsys.readouterr().out
    assert "win/success rate:" in out and "model:" in out and "learning curve:" in out
    first, second = (np.load(root / "qmix" / "graphmarl-Combat-3m-v0_1" / "evaluations.npz") for root in (trained_logs, tmp_path))
    np.testing.assert_array_equal(first["results"], second["results"])
    np.testing.assert_array_equal(first["ep_lengths"], second["ep_lengths"])


def test_train_writes_tensorboard_events(tmp_path, capsys):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tensorboard_dir = tmp_path / "tensorboard"
    train_command(["--algo", "qmix", "--env", TINY_ENV, "--seed", "0", "-f", str(tmp_path / "logs"), *TINY_TRAIN,
                   "-tb", str(tensorboard_dir)])
    assert f"tensorboard: {tensorboard_dir / 'graphmarl-Combat-3m-v0'}" in capsys.readouterr().out
    (event_file,) = (tensorboard_dir / "graphmarl-Combat-3m-v0").glob("*/events.out.tfevents.*")
    events = EventAccumulator(str(event_file))
    events.Reload()
    assert {"train/loss", "eval/mean_reward", "eval/success_rate"} <= set(events.Tags()["scalars"])
    assert [event.step for event in events.Scalars("eval/success_rate")] == [300]  # the final evaluation


def test_a_typo_given_on_the_command_line_fails_before_training(tmp_path):
    with pytest.raises(ValueError, match="lerning_rate"):
        train_command(["--algo", "qmix", "--env", TINY_ENV, "-f", str(tmp_path), "-n", "10", "-params", "lerning_rate:0.1"])


def test_enjoy_plays_greedy_episodes_and_records_a_video(trained_logs, tmp_path):
    video = tmp_path / "replay.gif"
    report = enjoy_command(
        ["--algo", "g2acg", "--env", TINY_ENV, "-f", str(trained_logs), "--n-episodes", "1", "--video", str(video)]
    )
    assert len(report.returns) == 1 and report.win_rate in (0.0, 1.0)
    assert video.stat().st_size > 1000
    report = enjoy_command(["--algo", "qmix", "--env", TINY_ENV, "-f", str(trained_logs), "--n-episodes", "5", "--n-envs", "2"])
    assert len(report.returns) == 5
    # -n counts team steps, as in RL Zoo: 60 of them over two worlds, and the episodes that end within them.
    report = enjoy_command(["--algo", "qmix", "--env", TINY_ENV, "-f", str(trained_logs), "-n", "60", "--n-envs", "2"])
    assert sum(report.lengths) <= 60


# ------------------------------------------------------------------------ shared layout (HGAT-PPO)
MPE_ENV = "graphmarl/CooperativeNavigation-v0"
# 300 team steps of 2 teams of 3 agents: six rollouts of 25 steps, evaluations at team steps 200 and 300.
SHARED_TRAIN = [
    "--env", MPE_ENV, "--seed", "0", "-n", "300", "--eval-freq", "200", "--eval-episodes", "3", "--n-eval-envs", "2",
    "-params", "n_envs:2", "n_steps:25", "batch_size:50", "n_epochs:2",
]


@pytest.fixture(scope="module")
def shared_logs(tmp_path_factory):
    """One tiny run of each shared-layout algorithm through rl_zoo3's train entry point."""
    logs = tmp_path_factory.mktemp("zoo_shared_logs")
    for algo in sorted(SHARED_LAYOUT_ALGOS):
        train_command(["--algo", algo, "-f", str(logs), *SHARED_TRAIN])
    return logs


@pytest.mark.parametrize("algo", sorted(SHARED_LAYOUT_ALGOS))
def test_shared_layout_training_counts_team_steps_and_team_episodes(shared_logs, algo):
    run = shared_logs / algo / "graphmarl-CooperativeNavigation-v0_1"
    assert (run / "best_model.zip").is_file() and (run / "monitor.csv").is_file()
    assert (run / "graphmarl-CooperativeNavigation-v0" / "config.yml").is_file()
    model = ZOO_ALGOS[algo].load(run / "graphmarl-CooperativeNavigation-v0.zip")
    assert model.num_timesteps == 300 * 3  # -n counts team steps; SB3 counts agent-steps
    evaluations = np.load(run / "evaluations.npz")
    assert list(evaluations["timesteps"]) == [200, 300]
    for key in ("results", "ep_lengths", "successes"):  # one record per team episode, not one per agent
        assert evaluations[key].shape == (2, 3), key
    assert set(np.unique(evaluations["successes"])) <= {0.0, 1.0}
    assert ((evaluations["ep_lengths"] >= 1) & (evaluations["ep_lengths"] <= 50)).all()


def test_hgat_ppo_acts_on_the_entity_graph_with_a_centralised_critic(shared_logs):
    from sb3_graphmarl.common.extractors import GlobalStateExtractor, HGATExtractor

    hgat = ZOO_ALGOS["ppo_hgat"].load(shared_logs / "ppo_hgat" / "graphmarl-CooperativeNavigation-v0_1" / "best_model.zip")
    assert isinstance(hgat.policy.pi_features_extractor, HGATExtractor)
    assert isinstance(hgat.policy.vf_features_extractor, GlobalStateExtractor)
    assert hgat.policy.vf_features_extractor.keys == ("state", "agent_id")
    mlp = ZOO_ALGOS["ppo_mlp"].load(shared_logs / "ppo_mlp" / "graphmarl-CooperativeNavigation-v0_1" / "best_model.zip")
    assert isinstance(mlp.observation_space, gym.spaces.Box)
    # One flat vector of the actor's information: own obs, agent id and the entity graph, no team state.
    local_parts = {key: space for key, space in hgat.observation_space.items() if key != "state"}
    assert mlp.observation_space.shape == (sum(int(np.prod(space.shape)) for space in local_parts.values()),)


def test_seeded_shared_layout_training_replays_exactly(shared_logs, tmp_path, capsys):
    train_command(["--algo", "ppo_hgat", "-f", str(tmp_path), *SHARED_TRAIN])
    assert "300 team steps (900 agent-steps)" in capsys.readouterr().out
    first, second = (np.load(root / "ppo_hgat" / "graphmarl-CooperativeNavigation-v0_1" / "evaluations.npz")
                     for root in (shared_logs, tmp_path))
    np.testing.assert_array_equal(first["results"], second["results"])


def test_shared_layout_runs_plot_against_team_steps(shared_logs, tmp_path):
    runs = load_runs([str(shared_logs)])
    assert {run.algo for run in runs} == set(SHARED_LAYOUT_ALGOS)
    rows = curve_table(runs, "win")
    assert sorted({row["timestep"] for row in rows}) == [200, 300]
    output = tmp_path / "shared.png"
    plot_learning_curves(runs, str(output))
    assert output.stat().st_size > 1000


def test_a_saved_hgat_ppo_model_plays_back_in_the_env_of_its_config(shared_logs):
    import yaml

    from sb3_graphmarl.zoo.enjoy import play_episodes
    from sb3_graphmarl.zoo.envs import make_zoo_vec_env

    run = shared_logs / "ppo_hgat" / "graphmarl-CooperativeNavigation-v0_1"
    config = dict(yaml.unsafe_load((run / "graphmarl-CooperativeNavigation-v0" / "config.yml").read_text()))
    assert config["layout_kwargs"] == {"global_view": True}
    env = make_zoo_vec_env("ppo_hgat", MPE_ENV, n_envs=1, seed=1, layout_kwargs=config["layout_kwargs"])
    model = ZOO_ALGOS["ppo_hgat"].load(run / "best_model.zip", env=env)
    report = play_episodes(model, env, n_episodes=2, team_size=3)  # two team episodes
    env.close()
    assert len(report.returns) == len(report.wins) == 2
    report = enjoy_command(
        ["--algo", "ppo_hgat", "--env", MPE_ENV, "-f", str(shared_logs), "--n-episodes", "4", "--n-envs", "2"]
    )
    assert len(report.returns) == 4 and report.win_rate is not None
    with pytest.raises(ValueError, match="joint layout"):
        make_zoo_vec_env("qmix", MPE_ENV, layout_kwargs={"global_view": True})


def test_team_evaluation_needs_whole_teams():
    from sb3_graphmarl.adapters import make_shared_vec_env
    from sb3_graphmarl.zoo.callbacks import TeamEvalCallback

    env = make_shared_vec_env(MPE_ENV, n_envs=2, seed=0)
    with pytest.raises(ValueError, match="whole number of teams of 4"):
        TeamEvalCallback(env, agents_per_team=4)
    with pytest.raises(ValueError, match="agents_per_team"):
        TeamEvalCallback(env, agents_per_team=0)
    env.close()


# 300 team steps of 2 teams of 3 marines: six rollouts of 25 steps, one evaluation at the end.
COMBAT_SHARED_TRAIN = [
    "--env", TINY_ENV, "--seed", "0", "-n", "300", "--eval-freq", "1000", "--eval-episodes", "2", "--n-eval-envs", "2",
    "-params", "n_envs:2", "n_steps:25", "batch_size:150", "n_epochs:2",
]


@pytest.fixture(scope="module")
def shared_combat_logs(tmp_path_factory):
    """One tiny run of each shared-layout algorithm on a combat map, with the file's layout options."""
    logs = tmp_path_factory.mktemp("zoo_shared_combat_logs")
    for algo in sorted(SHARED_LAYOUT_ALGOS):
        train_command(["--algo", algo, "-f", str(logs), *COMBAT_SHARED_TRAIN])
    return logs


@pytest.mark.parametrize("algo", sorted(SHARED_LAYOUT_ALGOS))
def test_shared_layout_training_on_a_combat_map_writes_win_rates(shared_combat_logs, algo):
    import yaml

    run = shared_combat_logs / algo / "graphmarl-Combat-3m-v0_1"
    assert (run / "best_model.zip").is_file() and (run / "monitor.csv").is_file()
    assert (run / "learning_curve.png").stat().st_size > 1000
    config = dict(yaml.unsafe_load((run / "graphmarl-Combat-3m-v0" / "config.yml").read_text()))
    assert config["layout_kwargs"]["invalid_action"] == "first_available"
    model = ZOO_ALGOS[algo].load(run / "graphmarl-Combat-3m-v0.zip")
    assert model.num_timesteps == 300 * 3
    evaluations = np.load(run / "evaluations.npz")
    assert list(evaluations["timesteps"]) == [300]
    assert evaluations["successes"].shape == evaluations["results"].shape == (1, 2)  # two team episodes
    assert set(np.unique(evaluations["successes"])) <= {0.0, 1.0}


def test_hgat_ppo_reads_the_combat_maps_entity_graph(shared_combat_logs):
    from sb3_graphmarl.common.extractors import GlobalStateExtractor, HGATExtractor
    from sb3_graphmarl.zoo.envs import make_zoo_vec_env

    model = ZOO_ALGOS["ppo_hgat"].load(shared_combat_logs / "ppo_hgat" / "graphmarl-Combat-3m-v0_1" / "best_model.zip")
    # The file's env_kwargs turn on the simulator's entity-graph view; its groups come from the space.
    assert model.policy.features_extractor_kwargs == {"hidden_dim": 64, "n_heads": 4}
    extractor = model.policy.pi_features_extractor
    assert extractor.flat_split is None and extractor.hgat.slot_groups == (0, 1, 1, 3, 3, 3)
    assert isinstance(model.policy.vf_features_extractor, GlobalStateExtractor)
    # The replay rebuilds the run's env options and layout, unavailable actions replaced (the engine raises
    # on them otherwise).
    report = enjoy_command(["--algo", "ppo_hgat", "--env", TINY_ENV, "-f", str(shared_combat_logs), "--n-episodes", "2"])
    assert len(report.returns) == 2 and report.win_rate in (0.0, 0.5, 1.0)
    # Without the Dict observation the extractor cannot find the graph, and says so.
    flat = make_zoo_vec_env("ppo_hgat", TINY_ENV, env_kwargs={"graph_obs": True}, layout_kwargs={"dict_obs": False})
    with pytest.raises(TypeError, match="Dict observation with keys"):
        HGATExtractor(flat.observation_space)
    flat.close()


# ------------------------------------------------------------------------------------------ plots
def _fake_run(root: Path, algo: str, env: str, run_id: int, wins: np.ndarray) -> None:
    folder = root / algo / f"{env}_{run_id}"
    folder.mkdir(parents=True)
    timesteps = np.arange(1, len(wins) + 1) * 1000
    successes = np.stack([np.r_[np.ones(int(round(w * 4))), np.zeros(4 - int(round(w * 4)))] for w in wins])
    np.savez(folder / "evaluations.npz", timesteps=timesteps, results=successes * 20.0, ep_lengths=np.full((len(wins), 4), 50),
             successes=successes)


def test_aggregates_score_every_run_of_uneven_seed_counts_and_name_the_envs_left_out(tmp_path):
    # 3 runs on one map and 2 on the other for "a", 1 and 2 for "b", and a map only "a" has
    finals = {("a", "m1"): [0.0, 0.5, 1.0], ("a", "m2"): [0.25, 1.0], ("b", "m1"): [0.5], ("b", "m2"): [0.0, 1.0]}
    for (algo, env), values in finals.items():
        for run_id, final in enumerate(values, 1):
            _fake_run(tmp_path, algo, env, run_id, np.array([0.0, final]))
    _fake_run(tmp_path, "a", "m3", 1, np.array([0.0, 1.0]))
    with pytest.warns(UserWarning, match=r"'m3': \['a'\]"):
        iqm_rows, improvement = aggregate_metrics(load_runs([str(tmp_path)]), "win", reps=20)
    iqm = {row["algo"]: row for row in iqm_rows}
    a_finals = finals["a", "m1"] + finals["a", "m2"]
    assert (iqm["a"]["n_runs"], iqm["a"]["n_envs"], iqm["b"]["n_runs"]) == (5, 2, 3)
    assert iqm["a"]["mean"] == pytest.approx(np.mean(a_finals))
    # per map, the fraction of (a, b) run pairs where a is higher (ties one half): m1 1.5/3, m2 2.5/4
    poi = {(row["algo_x"], row["algo_y"]): row["probability_of_improvement"] for row in improvement}
    assert poi["a", "b"] == pytest.approx((0.5 + 0.625) / 2)


def test_the_aggregate_statistics_are_rliables_on_ragged_groups_of_runs():
    from scipy.stats import trim_mean

    from sb3_graphmarl.zoo.plot import (
        interquartile_mean, pooled_interquartile_mean, probability_of_improvement, stratified_bootstrap_interval,
    )

    scores = np.random.default_rng(0).uniform(size=12)
    assert interquartile_mean(scores) == pytest.approx(trim_mean(scores, 0.25))
    assert interquartile_mean(np.array([0.0, 1.0, 2.0, 100.0])) == pytest.approx(1.5)
    assert interquartile_mean(np.array([0.0, 1.0, 11.0])) == pytest.approx(4.0)  # rliable trims whole runs only
    assert pooled_interquartile_mean({"a": np.array([0.0, 100.0]), "b": np.array([1.0, 2.0])}) == pytest.approx(1.5)
    # Pairs (1 vs 1, 1 vs 0, 2 vs 1, 2 vs 0): a tie and three wins on map a; map b only X has.
    x, y = {"a": np.array([1.0, 2.0]), "b": np.array([0.0])}, {"a": np.array([1.0, 0.0])}
    assert probability_of_improvement(x, y) == pytest.approx(3.5 / 4)
    assert probability_of_improvement(y, x) == pytest.approx(0.5 / 4)
    low, high = stratified_bootstrap_interval(probability_of_improvement, [x, y], reps=200, seed=0)
    assert 0.0 <= low <= 3.5 / 4 <= high <= 1.0
    # Resampling stays within each map: a map of identical runs contributes no spread.
    assert stratified_bootstrap_interval(pooled_interquartile_mean, [{"a": np.full(5, 0.7)}], reps=50, seed=0) == (
        pytest.approx(0.7), pytest.approx(0.7)
    )


def test_plot_renders_curves_with_confidence_bands_and_aggregates(trained_logs, tmp_path):
    fake = tmp_path / "logs"
    for env in ("graphmarl-Combat-8m-v0", "graphmarl-Combat-3m-v0"):
        for seed in range(3):
            _fake_run(fake, "strong", env, seed + 1, np.array([0.25, 0.5, 1.0]))
            _fake_run(fake, "weak", env, seed + 1, np.array([0.0, 0.25, 0.25 * seed]))
    runs = load_runs([str(fake)])
    assert len(runs) == 12 and {run.source for run in runs} == {"evaluations"}
    output = tmp_path / "curves.png"
    assert plot_learning_curves(runs, str(output)) == "win"
    assert output.stat().st_size > 1000
    rows = curve_table(runs, "win")
    last_weak = [r for r in rows if r["algo"] == "weak" and r["env"] == "graphmarl-Combat-8m-v0"][-1]
    expected_mean, expected_ci = mean_and_ci(np.array([[0.0], [0.25], [0.5]]))
    assert last_weak["mean"] == pytest.approx(0.25) and last_weak["ci95"] == pytest.approx(float(expected_ci[0]))
    assert expected_ci[0] == pytest.approx(0.25 / np.sqrt(3) * 4.302652, rel=1e-5)  # t(0.975, df=2)
    iqm_rows, improvement = aggregate_metrics(runs, "win", reps=200)
    iqm = {row["algo"]: row for row in iqm_rows}
    assert iqm["strong"]["iqm"] == pytest.approx(1.0) and iqm["strong"]["ci_low"] == pytest.approx(1.0)
    assert iqm["weak"]["iqm"] < iqm["strong"]["iqm"]
    poi = {(row["algo_x"], row["algo_y"]): row["probability_of_improvement"] for row in improvement}
    assert poi["strong", "weak"] == pytest.approx(1.0) and poi["weak", "strong"] == pytest.approx(0.0)
    # Saved zoo runs render too (from the command line, with CSV outputs beside the PNG).
    from sb3_graphmarl.zoo.plot import plot_command

    plot_command(["-f", str(trained_logs), "-o", str(tmp_path / "zoo.png"), "--reps", "50"])
    assert (tmp_path / "zoo.png").stat().st_size > 1000
    assert (tmp_path / "zoo.csv").read_text().startswith("algo,env,timestep,mean,ci95,n_runs")
    n_algos = len(JOINT_ALGOS)
    assert len((tmp_path / "zoo_improvement.csv").read_text().splitlines()) == 1 + n_algos * (n_algos - 1)


def test_a_run_without_evaluations_falls_back_to_its_training_episodes(tmp_path):
    folder = tmp_path / "qmix" / "graphmarl-Combat-3m-v0_1"
    folder.mkdir(parents=True)
    lines = ['#{"t_start": 0, "env_id": "x"}', "r,l,t,battle_won"] + [f"{i},10,0.0,{i % 2 == 0}" for i in range(40)]
    (folder / "monitor.csv").write_text("\n".join(lines) + "\n")
    run = load_run(str(folder), n_bins=4)
    assert run is not None and run.source == "monitor"
    assert list(run.timesteps) == [100, 200, 300, 400]
    np.testing.assert_allclose(run.values["win"], 0.5)
    np.testing.assert_allclose(run.values["return"], [4.5, 14.5, 24.5, 34.5])


def test_plot_rejects_a_folder_without_runs(tmp_path):
    with pytest.raises(ValueError, match="No runs"):
        plot_learning_curves([], str(tmp_path / "x.png"))


# -------------------------------------------------------------------------------------- benchmark
def test_benchmark_grid_commands_and_table(tmp_path):
    suite = Suite(("qmix", "g2acg"), ("graphmarl/Combat-3m-v0",), (0, 1), 5000)
    commands = run_commands(suite, str(tmp_path))
    assert len(commands) == 4
    algo, env, seed, command = commands[-1]
    assert (algo, seed) == ("g2acg", 1)
    assert command[command.index("-f") + 1] == os.path.join(str(tmp_path), "seed_1")
    assert command[command.index("-n") + 1] == "5000"
    assert SUITES["g2acg_paper"].quick().n_timesteps == 2000 and SUITES["g2acg_paper"].quick().seeds == (0,)
    table = markdown_table([{"algo": "qmix", "win_rate": 0.5, "command": "python -m x"}])
    assert table.splitlines()[2] == "| qmix | 0.5 | `python -m x` |"


def test_benchmark_resume_reuses_finished_runs_with_the_same_command(tmp_path, monkeypatch):
    suite = Suite(("qmix",), (TINY_ENV,), (0,), 300)
    train_args = [
        "--eval-freq", "1000", "--eval-episodes", "2", "--n-eval-envs", "2", "-params", "batch_size:2", "n_envs:1"
    ]
    (first,) = run_suite(suite, str(tmp_path), extra_args=train_args)
    assert first["status"] == "ok" and first["timesteps"] == 300
    # The training's output is kept beside its run folder, under a line naming the command.
    log_lines = (tmp_path / "seed_0" / "qmix" / (TINY_ENV.replace("/", "-") + ".train.log")).read_text().splitlines()
    assert log_lines[0].startswith("# ") and "--algo qmix" in log_lines[0] and len(log_lines) > 1

    def no_training(*args, **kwargs):
        raise AssertionError("a finished run was trained again")

    monkeypatch.setattr(benchmark, "run_training", no_training)
    assert run_suite(suite, str(tmp_path), extra_args=train_args, resume=True) == [first]
    # Another command (here: more test episodes) is a different run, so it trains, and a warning says why.
    with pytest.warns(UserWarning, match="finished with another command"), pytest.raises(
        AssertionError, match="trained again"
    ):
        run_suite(suite, str(tmp_path), extra_args=[*train_args, "--eval-episodes", "3"], resume=True)


def test_benchmark_record_restores_a_lost_log_folder_for_resume(tmp_path, monkeypatch):
    suite = Suite(("qmix",), (TINY_ENV,), (0,), 300)
    train_args = [
        "--eval-freq", "150", "--eval-episodes", "2", "--n-eval-envs", "2", "-params", "batch_size:2", "n_envs:1"
    ]
    logs, record = tmp_path / "logs", tmp_path / "record"
    (first,) = run_suite(suite, str(logs), extra_args=train_args, record_folder=str(record))
    kept = sorted(path.relative_to(record).as_posix() for path in record.rglob("*") if path.is_file())
    run = f"seed_0/qmix/{TINY_ENV.replace('/', '-')}_1"
    assert kept == sorted([f"seed_0/qmix/{TINY_ENV.replace('/', '-')}.train.log.gz"] + [f"{run}/{name}" for name in (
        "benchmark_row.json", "evaluations.npz",
        f"{TINY_ENV.replace('/', '-')}/args.yml", f"{TINY_ENV.replace('/', '-')}/command.txt",
        f"{TINY_ENV.replace('/', '-')}/config.yml",
    )]), kept  # no models; the training log gzipped
    shutil.rmtree(logs)
    shutil.copytree(record, logs)

    def no_training(*args, **kwargs):
        raise AssertionError("a recorded run was trained again")

    monkeypatch.setattr(benchmark, "run_training", no_training)
    assert run_suite(suite, str(logs), extra_args=train_args, resume=True) == [first]
    assert [int(t) for t in np.load(logs / run / "evaluations.npz")["timesteps"]] == [150, 300]


def test_benchmark_command_writes_table_win_and_return_curves(tmp_path):
    train_args = "--eval-freq 150 --eval-episodes 2 --n-eval-envs 2 -params batch_size:2 n_envs:1"
    (row,) = benchmark.benchmark_command([
        "--suite", "smoke", "--algos", "qmix", "--envs", TINY_ENV, "-n", "300", "--train-args", train_args,
        "-f", str(tmp_path / "logs"), "-o", str(tmp_path / "table"),
    ])
    assert row["status"] == "ok"
    for name in ("table.md", "table.csv", "table.png", "table_curves.csv", "table_return.png", "table_return_curves.csv"):
        assert (tmp_path / name).stat().st_size > 0, name
    returns = list(csv.DictReader(open(tmp_path / "table_return_curves.csv")))
    assert [int(r["timestep"]) for r in returns] == [150, 300]


def test_calibration_columns_read_the_first_evaluation_at_each_level(tmp_path):
    logs = tmp_path / "seed_0"
    _fake_run(logs, "qmix", "graphmarl-Combat-3m-v0", 1, np.array([0.0, 0.5, 0.25, 0.75]))
    row = benchmark._final_evaluation(str(logs / "qmix" / "graphmarl-Combat-3m-v0_1"))
    assert (row["win_rate"], row["best_win_rate"]) == (0.75, 0.75)
    assert (row["steps_to_50"], row["steps_to_80"]) == (2000, "")
    assert benchmark.first_step_at(np.array([10, 20]), np.array([0.8, 0.9]), 0.8) == 10


def test_benchmark_curves_leave_out_interrupted_attempts(tmp_path):
    logs = tmp_path / "seed_0"
    _fake_run(logs, "qmix", "graphmarl-Combat-3m-v0", 1, np.array([0.0, 0.25]))  # killed after two evaluations
    _fake_run(logs, "qmix", "graphmarl-Combat-3m-v0", 2, np.array([0.0, 0.25, 0.5, 1.0]))  # the resumed run
    finished = str(logs / "qmix" / "graphmarl-Combat-3m-v0_2")
    rows = [{"status": "ok", "run_folder": finished}, {"status": "failed (1)", "run_folder": ""}]
    (run,) = benchmark.finished_runs(rows)
    assert run.timesteps[-1] == 4000
    # All readable runs of the log folder, as `plot` reads them, end the common curve at 2000 steps, and say so.
    with pytest.warns(UserWarning, match=r"stops at 2000 steps.*_1'\]"):
        assert curve_table(load_runs([str(logs)]), "win")[-1]["timestep"] == 2000
    assert curve_table([run], "win")[-1]["timestep"] == 4000


# ------------------------------------------------------------------------------------------- tune
def test_tune_two_workers_share_one_journal_storage(tmp_path):
    storage = tmp_path / "study.log"
    tune_command([
        "--algo", "qmix", "--env", TINY_ENV, "-n", "200", "--seed", "0", "-f", str(tmp_path / "logs"),
        "--storage", str(storage), "--study-name", "zoo-test", "--n-workers", "2", "--n-trials", "1",
        "--eval-episodes", "2", "--n-eval-envs", "1", "--pruner", "none",
    ])
    journal = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(storage)))
    trials = optuna.load_study(study_name="zoo-test", storage=journal).trials
    assert len(trials) == 2
    assert all(trial.state == optuna.trial.TrialState.COMPLETE for trial in trials)
    assert trials[0].params != trials[1].params  # workers seeded apart sample different trials


def test_tuning_hgat_ppo_counts_team_steps(tmp_path):
    storage = tmp_path / "study.log"
    tune_command([
        "--algo", "ppo_hgat", "-f", str(tmp_path / "logs"), "--storage", str(storage), "--study-name", "ppo",
        "--n-trials", "1", "--n-evaluations", "2", "--pruner", "none", *SHARED_TRAIN,
    ])
    journal = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(storage)))
    (trial,) = optuna.load_study(study_name="ppo", storage=journal).trials
    assert trial.state == optuna.trial.TrialState.COMPLETE
    # 300 team steps (900 agent-steps) evaluated every 150 team steps: two reports to the pruner.
    assert sorted(trial.intermediate_values) == [1, 2]


def test_training_from_a_stored_trial_keeps_the_files_untuned_options(tmp_path):
    storage = str(tmp_path / "study.log")
    study = optuna.create_study(
        study_name="stored", storage=optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(storage))
    )
    for _ in range(2):  # rl_zoo3 skips --trial-id 0 (it tests the id for truth), so train from trial 1
        trial = study.ask()
        make_sampler("g2acg")(trial, 0, 1, {})
        study.tell(trial, 1.0)
    train_command([
        "--algo", "g2acg", "--env", TINY_ENV, "--seed", "0", "-f", str(tmp_path / "logs"), *TINY_TRAIN,
        "--storage", storage, "--study-name", "stored", "--trial-id", "1",
    ])
    import yaml

    config_file = tmp_path / "logs" / "g2acg" / "graphmarl-Combat-3m-v0_1" / "graphmarl-Combat-3m-v0" / "config.yml"
    config = dict(yaml.unsafe_load(config_file.read_text()))
    assert config["learning_rate"] == trial.params["learning_rate"]
    policy_kwargs = config["policy_kwargs"]
    assert policy_kwargs["hidden_dim"] == trial.params["hidden_dim"]
    assert policy_kwargs["coordination_kwargs"]["heads"] == trial.params["heads"]
    assert policy_kwargs["coordination_kwargs"]["mode"] == "official"  # from zoo/g2acg.yml, not tuned
    # The file's reference profile supplies the rest, and the config names it.
    assert config["profile"] == "pymarl2"
    trained = expand_profile("g2acg", config)["policy_kwargs"]
    assert trained["mixer_kwargs"] == dict(mixing_embed_dim=32, hypernet_layers=2, hypernet_embed=64)
    assert trained["hidden_dim"] == trial.params["hidden_dim"]


TERMINATED_BENCHMARK = """
import time
from concurrent.futures import ThreadPoolExecutor
from sb3_graphmarl.zoo import benchmark
with ThreadPoolExecutor(1) as pool, benchmark.trainings_end_with_this_process():
    future = pool.submit(benchmark.run_training, ["sleep", "60"])
    while not benchmark._RUNNING:
        time.sleep(0.01)
    print(next(iter(benchmark._RUNNING)).pid, flush=True)
    future.result()
"""


@pytest.mark.skipif(sys.platform == "win32", reason="SIGTERM and sleep are POSIX")
def test_a_terminated_benchmark_stops_its_trainings():
    import signal
    import subprocess

    runner = subprocess.Popen([sys.executable, "-c", TERMINATED_BENCHMARK], stdout=subprocess.PIPE, text=True)
    training = int(runner.stdout.readline())
    runner.send_signal(signal.SIGTERM)
    assert runner.wait(timeout=30) == 128 + signal.SIGTERM
    with pytest.raises(ProcessLookupError):  # ended and reaped, not left running on its own
        os.kill(training, 0)
