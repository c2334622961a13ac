"""The one policy interface every controller implements (Stable-Baselines3's ``predict``).

A policy is built from an env (single or vector, wrapped or not) and reads from it only
what a control designer may know: the control step, the *nominal* plant parameters and the
actuator limits.  It never reads the episode, the scenario or the faults.

``predict(obs, state=None, episode_start=None, deterministic=True)`` takes one observation
``(13,)`` or a batch ``(N, 13)`` of numbers (strings and object arrays are refused with a
``ValueError``) and returns ``(action, state)``: the action of the same leading shape (an empty
batch ``(0, 13)`` gives ``(0, 2)``), normalised to [−1, 1] like the env's action space, and
``state``, ``None`` but for recurrent policies, which also take it back.  Controllers with
internal (adaptive) state keep it per batch entry and reset it where ``episode_start`` is
true, where the observation's ``time_s`` is 0 (a fresh episode), on the first call, and
whenever the batch size changes (an empty batch changes nothing).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..dynamics import PlantKnowledge
from ..observation import ObsIndex, check_observation

__all__ = ["N_ACTIONS", "PlantKnowledge", "Policy"]

N_ACTIONS = 2
"""Entries of an action: one normalised command per elevator segment (the env's action space)."""


class Policy:
    """Base class: batching, validation and per-episode state resets around :meth:`_act`."""

    #: subclasses with adaptive state set this so resets are tracked per batch entry
    stateful: bool = False

    def __init__(self, env: Any):
        self.plant = PlantKnowledge.from_env(env)
        self._n: int | None = None

    # -- to implement -------------------------------------------------------------------------
    def _reset_state(self, n: int) -> None:
        """Allocate internal state for a batch of ``n`` (called on first use / size change)."""

    def _reset_entries(self, mask: NDArray[np.bool_], obs: NDArray[np.float64]) -> None:
        """Re-initialise the entries in ``mask`` from their first observation."""

    def _act(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """Normalised actions ``(N, 2)`` for observations ``(N, 13)`` (float64)."""
        raise NotImplementedError

    def _state(self) -> Any:
        """The recurrent state ``predict`` returns (SB3's second value); ``None`` for every policy
        that keeps its state inside (all the analytical ones)."""
        return None

    def _set_state(self, state: Any) -> None:
        """Take a recurrent state handed back to ``predict`` (ignored unless overridden)."""

    # -- the SB3 interface ----------------------------------------------------------------------
    def predict(
        self,
        observation: NDArray,
        state: Any = None,
        episode_start: NDArray | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], None]:
        """SB3-compatible: ``(action, state)`` for one observation or a batch.

        ``state`` is ``None`` except for recurrent policies, which return their state and accept
        it back (callers thread it through, as with SB3: ``a, state = p.predict(obs, state, ...)``).
        """
        obs = check_observation(observation)
        single = np.ndim(observation) == 1  # (after the check: np.ndim raises its own error on ragged lists)
        n = obs.shape[0]
        if n == 0:  # an empty batch: no aircraft to act for; the state of the last batch is left as it was
            return np.zeros((0, N_ACTIONS), dtype=np.float32), state
        fresh = obs[:, ObsIndex.TIME] == 0.0
        if self._n != n:
            self._reset_state(n)
            self._n = n
            fresh = np.ones(n, dtype=np.bool_)
        if episode_start is not None:
            es = np.asarray(episode_start)
            if es.dtype.kind not in "biu" or (es.dtype.kind in "iu" and not np.isin(es, (0, 1)).all()):
                raise ValueError(f"episode_start must be booleans (or 0/1), got {episode_start!r:.80}")
            es = es.astype(np.bool_).reshape(-1)
            if es.shape != (n,):
                raise ValueError(f"episode_start must have {n} entries, got shape {np.shape(episode_start)}")
            fresh = fresh | es
        if self.stateful and fresh.any():
            self._reset_entries(fresh, obs)
        if state is not None:
            self._set_state(state)
        try:
            raw = self._act(obs)
        except (ZeroDivisionError, FloatingPointError, OverflowError) as exc:  # e.g. V = 0 in a compiled law
            raise ValueError(f"{type(self).__name__} cannot act on this observation ({exc}); first row: "
                             f"{obs[0].tolist()}") from None  # fmt: skip
        if not np.isfinite(raw).all():  # never hand a NaN to the env (np.clip passes NaN through)
            rows = np.flatnonzero(~np.isfinite(raw).all(axis=1))
            raise ValueError(f"{type(self).__name__} produced a non-finite action for observation rows "
                             f"{rows[:10].tolist()}: {obs[rows[0]].tolist()}")  # fmt: skip
        action = np.clip(raw, -1.0, 1.0).astype(np.float32)
        return (action[0] if single else action), self._state()

    def reset(self) -> None:
        """Forget all internal state (the next call starts fresh episodes)."""
        self._n = None

    def __call__(self, observation: NDArray) -> NDArray[np.float32]:
        return self.predict(observation)[0]
