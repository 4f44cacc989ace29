"""The interface between value-decomposition algorithms and their coordination-graph modules.

A coordination module turns the agents' observations into per-agent messages that are appended to
each agent's recurrent-network input (``[obs, last action one-hot, agent id one-hot, message]``).
It never sees the GRU state, so the algorithm evaluates it for every time step of every episode of
a batch in one call.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch as th
from torch import nn


@dataclass
class CoordinationOutput:
    """:param messages: ``(B, T, N, message_dim)``
    :param aux_loss: scalar tensor added to the TD loss (e.g. GACG's group-distance loss), 0 if none
    :param stats: detached scalar diagnostics for the logger (edge density, attention entropy, ...)
    :param reusable: what of this pass depends on its inputs alone, or on parts of the module that never
        train, and so may be handed to :meth:`CoordinationModule.messages` of a copy of the module on the
        same inputs (the target network's pass over the batch the online network just read); None: nothing
    """

    messages: th.Tensor
    aux_loss: th.Tensor
    stats: dict[str, float] = field(default_factory=dict)
    reusable: Any = None


class CoordinationModule(nn.Module):
    """Base class: ``forward(obs, alive) -> CoordinationOutput``; ``messages(obs, alive, reuse)`` for a target
    network's pass (messages only, taking the online pass's ``reusable`` parts); ``step_messages`` for acting.

    :param obs_dim: per-agent observation length
    :param n_agents: number of agents N
    :ivar message_dim: length of the message appended to each agent's input (0 for none)
    :ivar history_len: how many recent time steps the module looks at for the message of step t
        (GACG's group divider uses the last ``l`` observations). When acting step by step, the
        algorithm passes the last ``history_len`` observations as ``obs`` and uses the output of the
        final step; over a whole episode it passes all steps and the module windows them itself,
        treating steps before the episode start as absent.
    """

    message_dim: int = 0
    history_len: int = 1
    #: False for a module whose output does not depend on the values of its input (no messages, no loss):
    #: the algorithm then hands it the bare observations rather than building the agent inputs for it.
    reads_inputs: ClassVar[bool] = True

    def __init__(self, obs_dim: int, n_agents: int) -> None:
        super().__init__()
        self.obs_dim = obs_dim
        self.n_agents = n_agents

    def forward(self, obs: th.Tensor, alive: th.Tensor) -> CoordinationOutput:
        """:param obs: ``(B, T, N, obs_dim)`` float
        :param alive: ``(B, T, N)`` bool; dead agents neither send nor receive messages
        """
        raise NotImplementedError

    def messages(self, obs: th.Tensor, alive: th.Tensor, reuse: Any = None) -> th.Tensor:
        """The messages alone, without the auxiliary loss and the diagnostics, as a target network needs them.

        :param obs: ``(B, T, N, obs_dim)`` float
        :param alive: ``(B, T, N)`` bool
        :param reuse: the ``reusable`` output of a copy of this module (same frozen parts) on the same
            ``obs`` and ``alive``, or None. The default ignores it and runs :meth:`forward`.
        :return: ``(B, T, N, message_dim)``
        """
        return self(obs, alive).messages

    def step_messages(self, obs: th.Tensor, alive: th.Tensor) -> th.Tensor:
        """The messages of the final step of a history, for acting step by step.

        The default runs :meth:`forward` on the whole history and keeps its last step; a module whose
        message of a step needs only that step (and its window) overrides it to compute that step alone.

        :param obs: ``(B, history_len, N, obs_dim)``, this step last
        :param alive: ``(B, history_len, N)`` bool
        :return: ``(B, 1, N, message_dim)``
        """
        return self(obs, alive).messages[:, -1:]


class NoCoordination(CoordinationModule):
    """QMIX/VDN: no messages."""

    reads_inputs = False

    def forward(self, obs: th.Tensor, alive: th.Tensor) -> CoordinationOutput:
        B, T, N, _ = obs.shape
        return CoordinationOutput(obs.new_zeros(B, T, N, 0), obs.new_zeros(()))
