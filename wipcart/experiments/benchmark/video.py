"""The video of an episode that ``wipcart evaluate --video`` writes: which steps it films (a
window of episode time at a frame rate), at what size, and the file (``.mp4`` through
imageio's ffmpeg, ``.gif`` through Pillow)."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wipcart.core.checks import is_number
from wipcart.evaluation.rollout import Trace, rollout
from wipcart.experiments.benchmark.specs import BenchmarkError

VIDEO_SUFFIXES = (".mp4", ".gif")
# Frames per second of episode time when --video-fps is not given: a GIF's frames cost
# far more bytes than a video codec's, so it takes every other one.
DEFAULT_FPS = {".mp4": 25.0, ".gif": 12.5}
# 272, not 270: the codec works on blocks of MP4_BLOCK_PX pixels a side, so an .mp4's sides
# are multiples of it (imageio-ffmpeg would otherwise resize each frame, with a warning).
DEFAULT_SIZE_PX = (480, 272)
MP4_BLOCK_PX = 8
_WINDOW_FORM = "START:END in seconds of the episode, e.g. 1:7"


def parse_window(text: str | None) -> tuple[float, float] | None:
    """``(start_s, end_s)`` from ``--video-window START:END`` (None stays None)."""
    if text is None:
        return None
    try:
        start_s, end_s = (float(part) for part in text.split(":"))
    except ValueError:  # not two parts, or a part not a number
        start_s = end_s = math.nan
    if not (math.isfinite(start_s) and math.isfinite(end_s)):
        raise BenchmarkError(f"--video-window must be {_WINDOW_FORM}; got {text!r}")
    return start_s, end_s


def parse_size(text: str | None) -> tuple[int, int] | None:
    """``(width_px, height_px)`` from ``--video-size WIDTHxHEIGHT`` (None stays None)."""
    if text is None:
        return None
    try:
        width_px, height_px = (int(part) for part in text.lower().split("x"))
    except ValueError:  # not two parts, or a part not a whole number
        width_px = height_px = 0
    if min(width_px, height_px) < 1:
        raise BenchmarkError(
            f"--video-size must be WIDTHxHEIGHT in whole pixels >= 1, e.g. 400x300; got {text!r}"
        )
    return width_px, height_px


@dataclass(frozen=True)
class Video:
    """What to film of an episode, checked when made (the env's own limits when it runs).

    Parameters
    ----------
    path
        The file: ``.mp4`` (ffmpeg) or ``.gif`` (Pillow; a frame identical to the one
        before merges into it, which then lasts longer, so a still scene has fewer frames
        for the same time). :func:`~wipcart.experiments.benchmark.evaluate.evaluate`
        refuses any other suffix before it runs.
    window_s
        ``(start, end)`` in seconds of episode time: frames at start, start + 1/fps, ...
        before end; None films the whole episode.
    fps
        Frames per second of episode time; one frame every ``1 / (fps dt)`` steps, so it
        must divide the env's step rate (100/s at 10 ms) into whole steps. None: 25 for an
        ``.mp4``, 12.5 for a ``.gif``.
    size_px
        ``(width, height)`` in pixels; an ``.mp4``'s are multiples of 8.
    """

    path: str
    window_s: tuple[float, float] | None = None
    fps: float | None = None
    size_px: tuple[int, int] = DEFAULT_SIZE_PX

    def __post_init__(self) -> None:
        if self.window_s is not None:
            _check_window(self.window_s)
        if self.fps is not None and not (
            is_number(self.fps) and math.isfinite(self.fps) and self.fps > 0
        ):
            raise BenchmarkError(f"--video-fps must be a number > 0, e.g. 12.5; got {self.fps!r}")
        _check_size(self.size_px, self.suffix)

    @property
    def suffix(self) -> str:
        """The file's suffix, lower case."""
        return Path(self.path).suffix.lower()

    def frames_per_s(self) -> float:
        """The frame rate given, else the default of the file's kind."""
        return self.fps if self.fps is not None else DEFAULT_FPS[self.suffix]

    def render_kwargs(self) -> dict[str, Any]:
        """The ``gym.make`` keywords of frames of this size."""
        width, height = self.size_px
        return {"render_mode": "rgb_array", "render_width": width, "render_height": height}

    def steps(self, dt_s: float, episode_steps: int) -> range:
        """The steps filmed (the frame of step k shows the state at k dt) of an episode of
        ``episode_steps`` steps of ``dt_s`` s; BenchmarkError if the frame rate or the
        window does not fit the env."""
        fps = self.frames_per_s()
        every = 1.0 / (fps * dt_s)
        if round(every) < 1 or abs(every - round(every)) > 1e-6 * every:
            rate = 1.0 / dt_s
            fits = ", ".join(f"{rate / k:g}" for k in (1, 2, 4, 5, 8, 10))
            raise BenchmarkError(
                f"--video-fps must divide the env's {rate:g} steps per second into whole steps "
                f"per frame, e.g. {fits}; got {fps:g}"
            )
        if self.window_s is None:
            return range(0, episode_steps, round(every))
        start_s, end_s = self.window_s
        length_s = episode_steps * dt_s
        if end_s > length_s + 1e-9:
            raise BenchmarkError(
                f"--video-window {start_s:g}:{end_s:g} ends after the episode's {length_s:g} s;"
                f" give an END <= {length_s:g}"
            )
        # The first step at or after each bound (1e-9: a bound on a step is that step).
        first, stop = (math.ceil(t / dt_s - 1e-9) for t in (start_s, end_s))
        return range(first, stop, round(every))

    def write(self, frames: list[np.ndarray], dt_s: float, every_steps: int) -> None:
        """Write ``frames``, one every ``every_steps`` steps of ``dt_s`` s."""
        if self.suffix == ".gif":
            import imageio.v3 as iio

            # Pillow's GIF takes each frame's duration in ms (stored in 10 ms units).
            frame_ms = every_steps * dt_s * 1000.0
            iio.imwrite(self.path, np.stack(frames), plugin="pillow", duration=frame_ms, loop=0)
            return
        import imageio.v2 as imageio

        try:
            imageio.mimsave(
                self.path, frames, fps=1.0 / (every_steps * dt_s), macro_block_size=MP4_BLOCK_PX
            )
        except (ImportError, ValueError, RuntimeError) as err:
            raise BenchmarkError(
                f"writing {self.path} needs an ffmpeg backend (pip install imageio-ffmpeg), or "
                f"use .gif ({err})"
            ) from err


def from_options(
    path: str | None, *, window: str | None, fps: float | None, size: str | None
) -> Video | None:
    """The :class:`Video` of ``evaluate``'s ``--video`` options (None without ``--video``)."""
    given = {"--video-window": window, "--video-fps": fps, "--video-size": size}
    if path is None:
        named = [flag for flag, value in given.items() if value is not None]
        if named:
            raise BenchmarkError(f"{', '.join(named)} set how to film; add --video FILE.gif")
        return None
    return Video(
        path, window_s=parse_window(window), fps=fps, size_px=parse_size(size) or DEFAULT_SIZE_PX
    )


def filmed_rollout(
    env: Any, policy: Any, seed: int, split: str, steps: range
) -> tuple[Trace, list[np.ndarray]]:
    """A rollout (the same episode as an unfilmed one) that also renders the ``steps``."""
    frames: list[np.ndarray] = []

    class Recorder:
        def __init__(self) -> None:
            self.k = 0
            self.signals = getattr(policy, "signals", {})

        def reset(self) -> None:
            if hasattr(policy, "reset"):
                policy.reset()

        def __call__(self, obs: np.ndarray) -> np.ndarray:
            if self.k in steps:
                frames.append(env.render())
            self.k += 1
            action = policy(obs)
            self.signals = getattr(policy, "signals", {})
            return action

    trace = rollout(env, Recorder(), seed=seed, options={"split": split})
    if not frames:
        raise BenchmarkError(
            f"episode 0 ended at {trace.steps * trace.dt:g} s, before --video-window starts "
            f"({steps.start * trace.dt:g} s): no frame to write; start it earlier"
        )
    return trace, frames


def _check_window(window_s: Any) -> None:
    if not (
        isinstance(window_s, tuple)
        and len(window_s) == 2
        and all(is_number(t) and math.isfinite(t) for t in window_s)
    ):
        raise BenchmarkError(f"--video-window must be {_WINDOW_FORM}; got {window_s!r}")
    start_s, end_s = window_s
    if start_s < 0:
        raise BenchmarkError(
            f"--video-window {start_s:g}:{end_s:g} starts before the episode; START must be >= 0"
        )
    if end_s <= start_s:
        raise BenchmarkError(
            f"--video-window {start_s:g}:{end_s:g} ends before it starts; give START < END, "
            "e.g. 1:7"
        )


def _check_size(size_px: Any, suffix: str) -> None:
    if not (
        isinstance(size_px, tuple)
        and len(size_px) == 2
        and all(isinstance(n, numbers.Integral) and not isinstance(n, bool) for n in size_px)
        and min(size_px) >= 1
    ):
        raise BenchmarkError(
            f"--video-size must be (width, height) in whole pixels >= 1; got {size_px!r}"
        )
    if suffix == ".mp4" and any(n % MP4_BLOCK_PX for n in size_px):
        width, height = (MP4_BLOCK_PX * math.ceil(n / MP4_BLOCK_PX) for n in size_px)
        raise BenchmarkError(
            f"--video-size of an .mp4 must be multiples of {MP4_BLOCK_PX} pixels (the codec's "
            f"blocks), e.g. {width}x{height}; got {size_px[0]}x{size_px[1]} (a .gif takes any)"
        )
