"""Helpers on the agent axis of the joint multi-agent layout: random available actions, one-hot agent ids.

The layout itself (a ``Dict`` observation with ``obs (N, obs_dim)``, ``state (state_dim,)``,
``action_mask (N, A)``, ``alive (N,)`` and possibly extra per-agent views, and ``MultiDiscrete([A] * N)``
actions) is the contract of ``graphmarl_envs.joint``; its check is
:func:`sb3_graphmarl.adapters.layout.check_joint_spaces`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th

__all__ = ["random_available_actions", "with_agent_ids"]


def random_available_actions(action_mask: np.ndarray, rng: Any = np.random) -> np.ndarray:
    """One uniformly random available action per agent: ``(..., A)`` masks -> ``(...)`` actions.

    :param action_mask: 0/1 or bool, 1 where an action is available
    :param rng: a ``np.random.Generator`` or the ``np.random`` module (SB3's seeded global stream)
    """
    # argmax of uniform scores over the available actions is a uniform choice among them
    return (rng.random(np.shape(action_mask)) * action_mask).argmax(axis=-1)


def with_agent_ids(features: th.Tensor | Sequence[th.Tensor], n_agent_ids: int) -> th.Tensor:
    """``(..., N, F)`` features followed by each agent's one-hot id (unchanged when ``n_agent_ids`` is 0).

    ``features`` may be several ``(..., N, F_k)`` parts: they and the ids are joined in one
    concatenation (a batch of episodes' inputs is large, so each copy of it counts).
    A parameter-shared network needs the id to give agents in the same situation different roles (as
    pymarl's ``obs_agent_id`` and MAAC's separate per-agent networks do).
    """
    parts = [features] if isinstance(features, th.Tensor) else list(features)
    if n_agent_ids:
        like = parts[0]
        ids = th.eye(like.shape[-2], dtype=like.dtype, device=like.device).expand(*like.shape[:-2], -1, -1)
        parts.append(ids)
    return parts[0] if len(parts) == 1 else th.cat(parts, dim=-1)
