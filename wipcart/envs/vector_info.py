"""The batched env's bookkeeping in Gymnasium's vector conventions: its counts and autoreset
mode, per-world seeds, the reset mask, and the info of a step as ``SyncVectorEnv`` would
assemble it.

A vector env's info maps each key of its worlds' infos to an array over the worlds beside
a boolean mask ``_key`` of the worlds that have it (``VectorEnv._add_info``). The batched
env computes a step's values as arrays already; :class:`StepInfo` lays them out so, and
merges the reset infos of the worlds that autoreset on the step with ``_add_info`` itself,
so that the result equals ``SyncVectorEnv``'s, array for array and dtype for dtype.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from wipcart.core.checks import is_number

AddInfo = Callable[[dict[str, Any], dict[str, Any], int], dict[str, Any]]


def world_seeds(seed: Any, num_worlds: int) -> list[int | None]:
    """Each world's reset seed: ``seed + k`` for an int, the list's ``k``-th, None for None
    (as ``SyncVectorEnv.reset``)."""
    if seed is None:
        return [None] * num_worlds
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return [int(seed) + k for k in range(num_worlds)]
    if isinstance(seed, Sequence) and not isinstance(seed, str) and len(seed) == num_worlds:
        return list(seed)
    raise ValueError(
        f"seed must be None, an int (world k gets seed + k) or a list of {num_worlds} seeds "
        f"(ints or None), got {seed!r}"
    )


def check_reset_mask(mask: Any, num_worlds: int) -> np.ndarray:
    """The worlds to reset: all for None, else ``mask``, a boolean array of shape
    ``(num_worlds,)`` with at least one True (``SyncVectorEnv``'s ``reset_mask``)."""
    if mask is None:
        return np.ones(num_worlds, dtype=bool)
    if not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_):
        raise TypeError(
            "options['reset_mask'] must be a NumPy array of dtype bool (True: reset that "
            f"world), got {mask!r}"
        )
    if mask.shape != (num_worlds,) or not mask.any():
        raise ValueError(
            f"options['reset_mask'] must have shape ({num_worlds},) and at least one True, "
            f"got {mask!r}"
        )
    return mask


class StepInfo:
    """The info of a step of ``num_worlds`` worlds, in ``SyncVectorEnv``'s layout."""

    def __init__(self, num_worlds: int) -> None:
        self.num_worlds = num_worlds

    def build(
        self,
        values: dict[str, Any],
        stepped: np.ndarray,
        resets: list[int],
        reset_infos: list[dict[str, Any]],
        add_info: AddInfo,
    ) -> dict[str, Any]:
        """The info of a step whose keys have the array ``values`` (dicts of arrays for a
        dict key), the worlds ``resets`` having reset instead of stepping, with their
        ``reset_infos``. A reset info has every key of a step's (``reward_terms`` empty)
        and ``params``, ``sensing`` and ``bump_schedule`` besides."""
        # One read-only mask for the keys every world has, new each step: a caller may keep
        # a step's info (Gymnasium's check_returned_data_not_reused), so no two steps share.
        every = np.ones(self.num_worlds, dtype=bool)
        every.flags.writeable = False
        info: dict[str, Any] = {}
        for key, value in values.items():
            if type(value) is dict:
                value = self._nested(key, value, stepped, resets, every)
            info[key] = value
            info["_" + key] = every
        for w, reset_info in zip(resets, reset_infos, strict=True):
            extras = {}
            for key, value in reset_info.items():
                if key not in values:
                    extras[key] = value
                elif isinstance(value, dict):
                    for sub, entry in value.items():
                        info[key][sub][w] = entry
                else:
                    info[key][w] = value
            info = add_info(info, extras, w)
        return info

    def _nested(
        self,
        key: str,
        value: dict[str, np.ndarray],
        stepped: np.ndarray,
        resets: list[int],
        every: np.ndarray,
    ) -> dict[str, Any]:
        """A dict key's arrays with their masks: ``reward_terms`` of the worlds that stepped,
        zero for the others as ``_add_info`` leaves them (none at all when every world
        reset: a reset's ``{}`` adds no key)."""
        mask = every
        terms = key == "reward_terms" and resets
        if terms and len(resets) == len(stepped):
            return {}
        if terms:
            mask = stepped.copy()
        out: dict[str, Any] = {}
        for sub, array in value.items():
            if terms:
                array[resets] = 0.0
            out[sub] = array
            out["_" + sub] = mask
        return out


def check_count(name: str, value: Any) -> None:
    """Refuse a count that is not a whole number >= 1."""
    if not (is_number(value) and value >= 1 and int(value) == value):
        raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")


def check_autoreset_mode(mode: Any) -> AutoresetMode:
    """The :class:`AutoresetMode` of ``mode`` (the enum or its value, as ``SyncVectorEnv``
    takes it); refuse SAME_STEP, which the batch does not implement, and anything else."""
    modes = {m.value.lower(): m for m in AutoresetMode}
    key = mode.value if isinstance(mode, AutoresetMode) else str(mode)
    found = modes.get(key.lower().replace("_", ""))
    if found not in (AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED):
        raise ValueError(
            f"autoreset_mode must be AutoresetMode.NEXT_STEP or DISABLED (or 'next_step', "
            f"'disabled'), got {mode!r}"
        )
    return found


def check_hold(hold_ended: Any, mode: AutoresetMode) -> bool:
    """Refuse ``hold_ended`` that is not a bool, or True outside DISABLED (in NEXT_STEP an
    ended world resets on its next step: there is nothing to hold)."""
    if not isinstance(hold_ended, bool):
        raise ValueError(f"hold_ended must be True or False, got {hold_ended!r}")
    if hold_ended and mode is not AutoresetMode.DISABLED:
        raise ValueError(
            "hold_ended=True needs autoreset_mode='disabled' (in NEXT_STEP mode an ended "
            "world resets on its next step)"
        )
    return hold_ended
