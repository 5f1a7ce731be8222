"""The frozen, versioned state of the batched env (what a checkpoint stores of it).

:meth:`GardenEelVectorEnv.get_state() <eelenv.envs.vector.GardenEelVectorEnv.get_state>`
returns an :class:`EnvState`: named read-only arrays (every mutable field of the
env: the two step buffers and which is current, the per-copy keys, episode and
step counters, flow state, stream seeds, the rings of pre-drawn starts, the done
flags, whether the env was seeded, and its NumPy generator's state as JSON) and a
format version. :meth:`set_state` checks the version, the names, and every
array's shape and dtype against the env before it changes anything, so a state
of another env version or another number of copies is refused, naming the
difference. Everything else of the env (scene, task matrices, spaces) is rebuilt
from its configuration. The arrays are plain, so a state is saved as ``.npz``
entries (:meth:`EnvState.to_arrays`) without pickle.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

__all__ = ["ENV_STATE_VERSION", "EnvState", "VECTOR_STATE_FIELDS", "generator_from_json",
           "generator_to_json"]

#: Bumped whenever the names, shapes or meaning of the state arrays change.
ENV_STATE_VERSION = 1

#: State name -> attribute of GardenEelVectorEnv ("np_random" is the generator state).
VECTOR_STATE_FIELDS: Mapping[str, str] = MappingProxyType({
    "Y": "_Y", "cur": "_cur", "key": "_key", "episode": "_episode", "t": "_t", "xi": "_xi",
    "seed": "_seed", "pool_end": "_pool_end", "pool_x0": "_pool_x0",
    "pool_xi0": "_pool_xi0", "pool_seed": "_pool_seed", "pool_obs": "_pool_obs",
    "done": "_done", "seeded": "_seeded", "np_random": "_np_random",
})


def _frozen(a: Any) -> np.ndarray:
    b = np.array(a, copy=True)
    if b.dtype.hasobject:
        raise ValueError(f"env state arrays must be plain, got dtype object ({a!r:.60})")
    b.setflags(write=False)
    return b


@dataclass(frozen=True)
class EnvState:
    """Named read-only arrays and the format version.

    Attributes
    ----------
    arrays : mapping of str to ndarray
        Copies, made read-only (``setflags(write=False)``); see
        :data:`VECTOR_STATE_FIELDS` for the names.
    version : int
        :data:`ENV_STATE_VERSION` when written.
    """

    arrays: Mapping[str, np.ndarray]
    version: int = ENV_STATE_VERSION

    def __post_init__(self) -> None:
        if isinstance(self.version, bool) or not isinstance(self.version, (int, np.integer)):
            raise ValueError(f"version must be an integer, got {self.version!r}")
        if not isinstance(self.arrays, Mapping):
            raise ValueError(f"arrays must be a mapping, got {type(self.arrays).__name__}")
        frozen = {str(k): _frozen(v) for k, v in self.arrays.items()}
        object.__setattr__(self, "version", int(self.version))
        object.__setattr__(self, "arrays", MappingProxyType(frozen))

    def layout(self) -> dict[str, tuple[tuple[int, ...], str]]:
        """``{name: (shape, dtype.str)}``."""
        return {k: (v.shape, v.dtype.str) for k, v in self.arrays.items()}

    def to_arrays(self, prefix: str = "env/") -> dict[str, np.ndarray]:
        """Plain ``.npz`` entries: ``prefix + name`` for each array, ``prefix + "version"``."""
        out = {prefix + k: np.asarray(v) for k, v in self.arrays.items()}
        out[prefix + "version"] = np.array(self.version, np.int64)
        return out

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], prefix: str = "env/") -> EnvState:
        """The inverse of :meth:`to_arrays` (entries without ``prefix`` are ignored)."""
        mine = {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}
        if "version" not in mine:
            raise ValueError(f"no {prefix}version entry: not an env state")
        version = mine.pop("version")
        if version.shape != () or version.dtype.kind not in "iu":
            raise ValueError(f"{prefix}version must be an integer scalar, got {version!r}")
        return cls(arrays=mine, version=int(version))

    def check_fits(self, expected: Mapping[str, tuple[tuple[int, ...], str]]) -> None:
        """``ValueError`` unless version, names, shapes and dtypes equal ``expected``."""
        if self.version != ENV_STATE_VERSION:
            raise ValueError(f"env state version {self.version}, this env reads version "
                             f"{ENV_STATE_VERSION}")
        have = self.layout()
        if set(have) != set(expected):
            missing, extra = sorted(set(expected) - set(have)), sorted(set(have) - set(expected))
            raise ValueError(f"env state does not fit this env: missing {missing}, "
                             f"unknown {extra}")
        diff = sorted(k for k in expected if have[k] != tuple(expected[k]))
        if diff:
            raise ValueError(f"env state does not fit this env: {diff[:5]} differ (state "
                             f"{[have[k] for k in diff[:3]]}, env "
                             f"{[tuple(expected[k]) for k in diff[:3]]})")


def generator_to_json(gen: np.random.Generator | None) -> str:
    """The bit generator's state as JSON (big integers stay exact); "null" for None."""
    return json.dumps(None if gen is None else gen.bit_generator.state)


def generator_from_json(text: str) -> np.random.Generator | None:
    """A generator in the state :func:`generator_to_json` wrote (``ValueError`` if bad)."""
    try:
        state = json.loads(text)
        if state is None:
            return None
        bg = getattr(np.random, state["bit_generator"])
        if not (isinstance(bg, type) and issubclass(bg, np.random.BitGenerator)):
            raise ValueError(f"{state['bit_generator']!r} is not a bit generator")
        gen = bg()
        gen.state = state
        return np.random.Generator(gen)
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        raise ValueError(f"env state np_random is not a generator state ({e})") from None
