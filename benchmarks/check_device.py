"""Check that every algorithm trains, acts, saves and loads on a device (for a GPU: ``--device cuda``).

For each learner (QMIX, DICG, GACG in both modes, G2ACG, MAHGAC, MAAC, HGAT-PPO) on a small env: a short
``learn``, greedy ``predict``, ``save`` and ``load`` onto the same device and onto the CPU, and a
comparison of the greedy actions (identical) and of the parameters (equal up to float rounding). A table
of pass/fail with the seconds each check took; the exit status is non-zero when any check fails.

Usage::

    python benchmarks/check_device.py --device cuda          # about two minutes on one GPU
    python benchmarks/check_device.py --device cpu --quick   # the same checks, smaller, on the CPU
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_graphmarl import DICG, G2ACG, GACG, MAAC, MAHGAC, QMIX, HGATPolicy, make_joint_vec_env, make_shared_vec_env

COMBAT = "graphmarl/Combat-3m-v0"
NAVIGATION = "graphmarl/CooperativeNavigation-v0"


def vd_learner(cls: type, **policy_kwargs: Any) -> Callable[[str, int], tuple[BaseAlgorithm, Any]]:
    def build(device: str, seed: int) -> tuple[BaseAlgorithm, Any]:
        env = make_joint_vec_env(COMBAT, n_envs=2, seed=seed)
        model = cls("GraphPolicy", env, seed=seed, batch_size=4, learning_starts=0, buffer_size=64,
                    device=device, policy_kwargs=policy_kwargs or None)
        return model, env

    return build


def soft_ac_learner(cls: type, policy: str) -> Callable[[str, int], tuple[BaseAlgorithm, Any]]:
    def build(device: str, seed: int) -> tuple[BaseAlgorithm, Any]:
        env = make_joint_vec_env(NAVIGATION, n_envs=2, seed=seed, env_kwargs={"N": 3})
        model = cls(policy, env, seed=seed, batch_size=32, learning_starts=64, buffer_size=1000,
                    train_freq=1, gradient_steps=1, device=device)
        return model, env

    return build


def hgat_ppo(device: str, seed: int) -> tuple[BaseAlgorithm, Any]:
    env = make_shared_vec_env(NAVIGATION, n_envs=2, seed=seed, env_kwargs={"N": 3})
    model = PPO(HGATPolicy, env, seed=seed, n_steps=32, batch_size=48, n_epochs=1, device=device,
                policy_kwargs={"features_extractor_kwargs": {"hidden_dim": 32, "n_heads": 2}})
    return model, env


LEARNERS: dict[str, Callable[[str, int], tuple[BaseAlgorithm, Any]]] = {
    "qmix": vd_learner(QMIX),
    "dicg": vd_learner(DICG),
    "gacg_official": vd_learner(GACG, coordination_kwargs={"mode": "official"}),
    "gacg_paper": vd_learner(GACG, coordination_kwargs={"mode": "paper"}),
    "g2acg": vd_learner(G2ACG),
    "mahgac": soft_ac_learner(MAHGAC, "HGATPolicy"),
    "maac": soft_ac_learner(MAAC, "AttentionPolicy"),
    "hgat_ppo": hgat_ppo,
}


def greedy_actions(model: BaseAlgorithm, obs: Any) -> np.ndarray:
    return model.predict(obs, deterministic=True)[0]


def check(name: str, device: str, steps: int, folder: Path) -> None:
    """Raise an ``AssertionError`` naming what differs."""
    model, env = LEARNERS[name](device, 0)
    model.learn(steps)
    parameter = next(model.policy.parameters())
    assert parameter.device.type == th.device(device).type, f"parameters on {parameter.device}, not {device}"
    obs = env.reset()
    actions = greedy_actions(model, obs)
    path = folder / f"{name}.zip"
    model.save(path)
    for load_device in dict.fromkeys([device, "cpu"]):
        loaded = type(model).load(path, env=env, device=load_device)
        assert np.array_equal(greedy_actions(loaded, obs), actions), f"greedy actions differ after load on {load_device}"
        for (key, a), b in zip(model.policy.state_dict().items(), loaded.policy.state_dict().values(), strict=True):
            assert th.allclose(a.cpu().float(), b.cpu().float(), atol=1e-6), f"parameter {key} differs on {load_device}"
    loaded.learn(steps // 4, reset_num_timesteps=False)  # training resumes from a loaded model
    env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--quick", action="store_true", help="fewer training steps")
    parser.add_argument("--learners", nargs="+", choices=list(LEARNERS), default=list(LEARNERS))
    args = parser.parse_args()
    if args.device.startswith("cuda") and not th.cuda.is_available():
        parser.error("--device cuda: torch sees no CUDA device (torch.cuda.is_available() is False)")
    steps = 200 if args.quick else 1000
    failures = 0
    with tempfile.TemporaryDirectory() as folder:
        for name in args.learners:
            start = time.perf_counter()
            try:
                check(name, args.device, steps, Path(folder))
                status = "ok"
            except Exception as error:  # report every learner, then fail
                failures += 1
                status = f"FAILED: {type(error).__name__}: {error}"
                traceback.print_exc()
            print(f"{name:14s} {args.device:6s} {time.perf_counter() - start:6.1f} s  {status}", flush=True)
    if args.device.startswith("cuda"):
        print(f"device: {th.cuda.get_device_name()}, torch {th.__version__}")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
