"""MAAC's reference implementation on our formation tasks, beside our MAAC at the same settings.

The reference is the authors' code (shariqiqbal2810/MAAC: ``AttentionSAC``, its attention critic,
policies and replay buffer), imported from a clone of it and driven here in the loop of its ``main.py``:
every team step the parallel worlds act with sampled actions, the transitions are pushed, and every
``--steps-per-update`` team steps ``--updates`` rounds of critic update, policy update and target update
are made on minibatches of ``--batch-size`` (rewards normalised per agent by the buffer's mean and std, as
its ``sample`` does). What differs from its own tasks is the env: one of ours (N agents, 5 moves each), on
episodes that run to the time limit as MAAC's do (``terminate_on_success=False``), every agent reading its
own observation and its entity graph (teammates' and landmarks' offsets) flattened, the input of our
``teammates`` plateau variant; per-agent rewards are the env's ``info["agent_rewards"]``. A time-out is
stored as not done, as MAAC's tasks never end otherwise; the stored next observation of the last step is
the episode's final one, not the next episode's first.

The defaults are the settings of our recorded ``teammates_centred_4updates_fixed_length`` runs
(``benchmarks/results/soft_ac_plateau/runs_ends``: ``zoo/maac_mpe_cpu.yml`` with four updates per step of
the 12 teams): batch 256, gamma 0.95, tau 0.005, learning rates 1e-3, temperature 0.01 (the reference's
``reward_scale`` 100), a 200k replay, updates from 1024 transitions on; the reference's networks keep their
script's widths (128, 4 attention heads). ``--script`` runs MAAC's own script instead (batch 1024, 4
updates per 100 team steps, tau 0.001, gamma 0.99, a 1M replay). The reference keeps one actor per agent and
per-agent critic encoders and heads, where ours shares them across the team, and normalises the inputs
of its actors and critic encoders with a BatchNorm without affine parameters, which ours does not
(``--no-input-norm`` takes those out). Its critic reads what its actor reads, the entity graph included,
where ours reads each agent's own observation (``--critic-own-obs``).

Test protocol (the ``soft_ac_plateau`` suite's): every ``--eval-freq`` team steps and at the end, 100
greedy episodes over 10 worlds that end on success; success rate, mean team return, and the mean matched
distance over the all-on-the-centre one at the episodes' ends.

The reference is not a dependency of the package; clone it beside it first::

    git clone https://github.com/shariqiqbal2810/MAAC /tmp/MAAC

Usage::

    python benchmarks/cross_check_maac.py --maac-repo /tmp/MAAC --seeds 0 1 --out benchmarks/results/soft_ac_plateau/reference_maac
    python benchmarks/cross_check_maac.py --maac-repo /tmp/MAAC --task LinearFormation --seeds 0 --timesteps 100000 --out ...
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
import torch as th

from sb3_graphmarl.adapters import make_joint_vec_env

OURS = dict(batch_size=256, gamma=0.95, tau=0.005, steps_per_update=12, updates=4, buffer_size=200_000)
SCRIPT = dict(batch_size=1024, gamma=0.99, tau=0.001, steps_per_update=100, updates=4, buffer_size=1_000_000)


class _NoLogger:
    """The reference's updates log to a TensorboardX writer unconditionally."""

    def add_scalar(self, *args, **kwargs) -> None:
        pass

    add_scalars = add_scalar


def load_reference(repo: str):
    """``(AttentionSAC, ReplayBuffer)`` of a clone of shariqiqbal2810/MAAC."""
    if not os.path.isfile(os.path.join(repo, "algorithms", "attention_sac.py")):
        raise SystemExit(f"--maac-repo {repo!r} is not a clone of shariqiqbal2810/MAAC (no algorithms/attention_sac.py)")
    sys.path.insert(0, os.path.abspath(repo))
    from algorithms.attention_sac import AttentionSAC
    from utils.buffer import ReplayBuffer

    return AttentionSAC, ReplayBuffer


def agent_inputs(obs: dict[str, np.ndarray]) -> np.ndarray:
    """``(worlds, N, D)``: each agent's own observation and its entity graph, flattened."""
    worlds, n_agents = obs["obs"].shape[:2]
    return np.concatenate([obs["obs"], obs["entities"].reshape(worlds, n_agents, -1)], axis=-1).astype(np.float32)


def act(model, inputs: np.ndarray, explore: bool) -> tuple[np.ndarray, list[np.ndarray]]:
    """Integer actions ``(worlds, N)`` and the reference's per-agent one-hot actions."""
    torch_obs = [th.as_tensor(inputs[:, agent]) for agent in range(inputs.shape[1])]
    with th.no_grad():
        one_hot = [action.numpy() for action in model.step(torch_obs, explore=explore)]
    return np.stack(one_hot, axis=1).argmax(-1), one_hot


def evaluate(model, task: str, seed: int, episodes: int = 100, worlds: int = 10) -> dict[str, float]:
    """Greedy test episodes ending on success (N = 3), ``episodes / worlds`` in each world."""
    env = make_joint_vec_env(f"graphmarl/{task}-v0", n_envs=worlds, seed=seed, env_kwargs=dict(N=3, n_max=3))
    obs = env.reset()
    per_world = episodes // worlds
    done_counts = np.zeros(worlds, dtype=int)
    returns = np.zeros(worlds)
    successes, totals, ratios = [], [], []
    while (done_counts < per_world).any():
        actions, _ = act(model, agent_inputs(obs), explore=False)
        obs, rewards, dones, infos = env.step(actions)
        returns += rewards
        for world in np.flatnonzero(dones):
            if done_counts[world] < per_world:
                info = infos[world]
                successes.append(float(info["is_success"]))
                totals.append(returns[world])
                ratios.append(info["mean_matched_distance"] / info["centre_matched_distance"])
                done_counts[world] += 1
            returns[world] = 0.0
    env.close()
    return dict(success=float(np.mean(successes)), team_return=float(np.mean(totals)),
                matched_over_centre=float(np.mean(ratios)))


def without_input_norm(model) -> None:
    """Replace the reference's input BatchNorm layers (its actors' and critics', ``norm_in=True``) by identities."""
    for agent in model.agents:
        agent.policy.in_fn = agent.target_policy.in_fn = th.nn.Identity()
    for critic in (model.critic, model.target_critic):
        for encoder in (*critic.critic_encoders, *critic.state_encoders):
            for name in ("enc_bn", "s_enc_bn"):
                if name in encoder._modules:
                    encoder._modules[name] = th.nn.Identity()


def critic_reads_own_observation(model, own_dim: int) -> None:
    """Make the reference's critics read each agent's own observation only (its first ``own_dim`` inputs,
    without the entity graph), as our MAAC's critic does."""
    for critic in (model.critic, model.target_critic):
        full_forward = critic.forward
        critic.forward = lambda inps, *a, _forward=full_forward, **kw: _forward(
            [(state[:, :own_dim], action) for state, action in inps], *a, **kw
        )


def train_reference(args: argparse.Namespace, seed: int) -> list[dict]:
    """One run of the reference; its evaluations as rows."""
    AttentionSAC, ReplayBuffer = load_reference(args.maac_repo)
    th.manual_seed(seed)
    np.random.seed(seed)
    settings = SCRIPT if args.script else OURS
    env = make_joint_vec_env(
        f"graphmarl/{args.task}-v0", n_envs=args.worlds, seed=seed,
        env_kwargs=dict(N=3, n_max=3, terminate_on_success=False),
    )
    obs = env.reset()
    inputs = agent_inputs(obs)
    n_agents, input_dim = inputs.shape[1:]
    n_actions = int(env.action_space.nvec[0])
    own_dim = obs["obs"].shape[-1]
    sizes = [(own_dim if args.critic_own_obs else input_dim, n_actions)] * n_agents
    model = AttentionSAC(
        [dict(num_in_pol=input_dim, num_out_pol=n_actions)] * n_agents, sizes,
        gamma=settings["gamma"], tau=settings["tau"], pi_lr=args.learning_rate, q_lr=args.learning_rate,
        reward_scale=1.0 / args.temperature, pol_hidden_dim=128, critic_hidden_dim=128, attend_heads=4,
    )
    if args.no_input_norm:
        without_input_norm(model)
    if args.critic_own_obs:
        critic_reads_own_observation(model, own_dim)
    model.prep_rollouts(device="cpu")
    buffer = ReplayBuffer(settings["buffer_size"], n_agents, [input_dim] * n_agents, [n_actions] * n_agents)
    logger, rows, t, start = _NoLogger(), [], 0, time.perf_counter()
    next_eval = args.eval_freq
    while t < args.timesteps:
        actions, one_hot = act(model, inputs, explore=True)
        obs, _, dones, infos = env.step(actions)
        next_inputs = agent_inputs(obs)
        stored_next = next_inputs.copy()
        for world in np.flatnonzero(dones):
            stored_next[world] = agent_inputs({k: v[None] for k, v in infos[world]["terminal_observation"].items()})[0]
        rewards = np.stack([info["agent_rewards"] for info in infos]).astype(np.float32)
        ended = np.array([done and not info["TimeLimit.truncated"] for done, info in zip(dones, infos)])
        buffer.push(inputs, one_hot, rewards, stored_next, np.repeat(ended[:, None], n_agents, axis=1))
        inputs = next_inputs
        t += args.worlds
        if len(buffer) >= max(settings["batch_size"], args.learning_starts) and (
            t % settings["steps_per_update"]
        ) < args.worlds:
            model.prep_training(device="cpu")
            for _ in range(settings["updates"]):
                sample = buffer.sample(settings["batch_size"])
                model.update_critic(sample, logger=logger)
                model.update_policies(sample, logger=logger)
                model.update_all_targets()
            model.prep_rollouts(device="cpu")
        if t >= next_eval or t >= args.timesteps:
            rows.append(dict(seed=seed, timesteps=t, seconds=round(time.perf_counter() - start, 1),
                             **evaluate(model, args.task, seed=10_000 + seed)))
            print(json.dumps(rows[-1]), flush=True)
            next_eval += args.eval_freq
    env.close()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maac-repo", required=True, help="a clone of shariqiqbal2810/MAAC")
    parser.add_argument("--task", default="PolygonFormation", choices=("PolygonFormation", "LinearFormation"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--timesteps", type=int, default=100_000, help="team steps")
    parser.add_argument("--worlds", type=int, default=12, help="parallel worlds (the reference's rollout threads)")
    parser.add_argument("--learning-rate", type=float, default=1e-3)
    parser.add_argument("--temperature", type=float, default=0.01, help="alpha (1 / the reference's reward_scale)")
    parser.add_argument("--learning-starts", type=int, default=1024, help="transitions before the first update")
    parser.add_argument("--eval-freq", type=int, default=20_000, help="team steps between tests")
    parser.add_argument("--script", action="store_true", help="MAAC's own script settings instead of ours")
    parser.add_argument("--no-input-norm", action="store_true",
                        help="without the reference's input BatchNorm (which our MAAC does not have)")
    parser.add_argument("--critic-own-obs", action="store_true",
                        help="the critic reads each agent's own observation only, as ours (not the entity graph)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", required=True, help="writes <out>.json (every test of every seed)")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    rows = [row for seed in args.seeds for row in train_reference(args, seed)]
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(f"{args.out}.json", "w") as handle:
        json.dump(dict(task=args.task, settings="script" if args.script else "ours",
                       input_norm=not args.no_input_norm, critic_reads="obs" if args.critic_own_obs else "obs+entities",
                       args=vars(args), tests=rows),
                  handle, indent=1)


if __name__ == "__main__":
    main()
