"""Loading a pickled replay buffer into a model, refusing one that does not fit it.

SB3's ``load_replay_buffer`` accepts only its ``ReplayBuffer`` family and takes any buffer of that kind;
a buffer of another team size or map would only fail later, deep inside an update, or not at all.
"""

from __future__ import annotations

import io
import pathlib
from typing import TypeVar

from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import BaseBuffer
from stable_baselines3.common.save_util import load_from_pkl

BufferT = TypeVar("BufferT", bound=BaseBuffer)


def load_matching_replay_buffer(
    model: BaseAlgorithm, path: str | pathlib.Path | io.BufferedIOBase, buffer_class: type[BufferT]
) -> BufferT:
    """Unpickle a replay buffer for ``model``, placed on its device.

    :param model: the algorithm that will sample from it
    :param path: the pickle file written by ``save_replay_buffer``
    :param buffer_class: the buffer class the algorithm uses
    :return: the buffer
    :raises TypeError: the pickle holds something else
    :raises ValueError: the buffer was filled with other observation or action spaces (another team
        size, map or task)
    """
    buffer = load_from_pkl(path, model.verbose)
    if not isinstance(buffer, buffer_class):
        raise TypeError(f"Expected a pickled {buffer_class.__name__}, got {type(buffer).__name__}.")
    for what, stored, expected in (
        ("observation", buffer.observation_space, model.observation_space),
        ("action", buffer.action_space, model.action_space),
    ):
        if stored != expected:
            raise ValueError(
                f"the replay buffer does not fit this model ({space_difference(what, stored, expected)}): "
                "it comes from another task or team size"
            )
    buffer.device = model.device
    return buffer


def space_difference(what: str, stored: spaces.Space, expected: spaces.Space) -> str:
    """A short account of how two unequal spaces differ: the first ``Dict`` entry that does, by shape
    when the shapes differ.

    :param what: the name of the space, for the message
    :param stored: the buffer's space
    :param expected: the model's space
    """
    if isinstance(stored, spaces.Dict) and isinstance(expected, spaces.Dict):
        if set(stored.spaces) != set(expected.spaces):
            stored_keys, expected_keys = sorted(stored.spaces), sorted(expected.spaces)
            return f"{what} keys {stored_keys} in the buffer, {expected_keys} in the model"
        key = next(key for key in expected.spaces if stored[key] != expected[key])
        return space_difference(f"{what} {key!r}", stored[key], expected[key])
    if stored.shape != expected.shape:
        return f"{what} of shape {stored.shape} in the buffer, {expected.shape} in the model"
    return f"{what} space {stored} in the buffer, {expected} in the model"
