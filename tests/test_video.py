"""``wipcart evaluate --video``: a GIF of a window of the episode at the rate and size asked,
the same bytes from two runs, and every bad option refused before a frame is rendered."""

from __future__ import annotations

import shlex
from pathlib import Path

import gymnasium as gym
import imageio.v3 as iio
import numpy as np
import pytest
from PIL import Image

from wipcart.cli import build_parser, main
from wipcart.envs.rendering import SceneRenderer
from wipcart.experiments.benchmark import evaluate, video
from wipcart.experiments.benchmark.specs import BenchmarkError
from wipcart.experiments.benchmark.video import Video

ENV = "wipcart/PushCartRamp-v2"
# 3 s to 3.5 s: the robot drives the cart onto the ramp, so each frame differs from the last
# (a GIF merges a frame identical to the one before into it).
WINDOW_S = (3.0, 3.5)
FPS = 12.5  # one frame every 8 steps of 10 ms
SIZE_PX = (160, 120)


@pytest.fixture(scope="module")
def two_gifs(tmp_path_factory):
    """The same window filmed by two runs of one episode."""
    out = tmp_path_factory.mktemp("gif")
    paths = [out / "first.gif", out / "second.gif"]
    for path in paths:
        film = Video(str(path), window_s=WINDOW_S, fps=FPS, size_px=SIZE_PX)
        evaluate.evaluate(ENV, "lqr_dob_ff", split="test", seed=0, video=film)
    return paths


def test_a_gif_holds_the_windows_frames_at_the_rate_and_size_asked(two_gifs):
    # Frames at 3.00, 3.08, ..., 3.48 s: ceil(0.5 s x 12.5/s) = 7, each shown 80 ms.
    frames = iio.imread(two_gifs[0], index=None)
    assert frames.shape[:3] == (7, SIZE_PX[1], SIZE_PX[0])
    with Image.open(two_gifs[0]) as gif:
        assert gif.format == "GIF" and gif.n_frames == 7 and gif.info["loop"] == 0
        durations_ms = []
        for k in range(gif.n_frames):
            gif.seek(k)
            durations_ms.append(gif.info["duration"])
    assert durations_ms == [80] * 7


def test_two_runs_write_the_same_gif(two_gifs):
    first, second = (p.read_bytes() for p in two_gifs)
    assert first == second


def test_the_cli_writes_the_gif_it_is_asked_for(tmp_path):
    gif = tmp_path / "push.gif"
    args = ["evaluate", "--env", ENV, "--controller", "lqr_dob_ff", "--video", str(gif)]
    window = ["--video-window", "3:3.2", "--video-fps", "25", "--video-size", "96x64"]
    assert main([*args, *window]) == 0
    assert iio.imread(gif, index=None).shape[:3] == (5, 64, 96)  # 0.2 s x 25/s


@pytest.fixture
def no_rendering(monkeypatch):
    """Fail the test if an episode runs or a frame is rendered."""

    def refuse(*args, **kwargs):
        raise AssertionError("an episode ran or a frame was rendered before the check")

    for name in ("filmed_rollout", "rollout"):
        monkeypatch.setattr(evaluate, name, refuse)
    monkeypatch.setattr(SceneRenderer, "render", refuse)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--video-window", "3:1"], "--video-window 3:1 ends before it starts; give START < END"),
        (["--video-window", "2:2"], "--video-window 2:2 ends before it starts"),
        (["--video-window", "1:20"], "ends after the episode's 16 s; give an END <= 16"),
        (["--video-window=-1:2"], "starts before the episode; START must be >= 0"),
        (["--video-window", "a:b"], "--video-window must be START:END in seconds of the episode"),
        (["--video-window", "1"], "--video-window must be START:END"),
        (["--video-window", "1:nan"], "--video-window must be START:END"),
        (["--video-fps", "15"], "must divide the env's 100 steps per second into whole steps"),
        (["--video-fps", "0"], "--video-fps must be a number > 0"),
        (["--video-size", "400"], "--video-size must be WIDTHxHEIGHT in whole pixels >= 1"),
        (["--video-size", "0x300"], "--video-size must be WIDTHxHEIGHT"),
    ],
)
def test_a_bad_video_option_is_refused_before_rendering(
    tmp_path, capsys, no_rendering, options, message
):
    gif = tmp_path / "new" / "a.gif"
    args = ["evaluate", "--env", ENV, "--controller", "lqr_dob_ff", "--video", str(gif)]
    assert main([*args, *options]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "new").exists()  # the folder made for the file is removed


def test_an_mp4_takes_only_the_codecs_block_sizes(tmp_path, capsys, no_rendering):
    args = ["evaluate", "--env", ENV, "--video", str(tmp_path / "a.mp4")]
    assert main([*args, "--video-size", "400x300"]) == 2
    assert "an .mp4 must be multiples of 8 pixels (the codec's blocks), e.g. 400x304" in (
        capsys.readouterr().err
    )


def test_video_options_without_a_video_are_refused(capsys, no_rendering):
    assert main(["evaluate", "--env", ENV, "--video-window", "1:7", "--video-fps", "10"]) == 2
    assert "--video-window, --video-fps set how to film; add --video FILE.gif" in (
        capsys.readouterr().err
    )


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_an_unwritable_video_path_is_refused_before_rendering(
    tmp_path, capsys, no_rendering, suffix
):
    args = ["evaluate", "--env", "wipcart/ObserverTest-v1", "--controller", "lqr", "--video"]
    (tmp_path / f"a{suffix}").mkdir()
    assert main([*args, str(tmp_path / f"a{suffix}")]) == 2
    assert f"a{suffix} is a folder; name a file in it" in capsys.readouterr().err
    (tmp_path / "file").write_text("")
    assert main([*args, str(tmp_path / "file" / f"b{suffix}")]) == 2
    assert "check the paths given" in capsys.readouterr().err


def test_a_window_after_the_episode_ended_is_refused_not_written(tmp_path):
    gif = tmp_path / "a.gif"
    still = ("still", lambda env: lambda obs: np.zeros(1, dtype=np.float32))  # falls in 2 s
    with pytest.raises(BenchmarkError, match=r"before --video-window starts \(10 s\): no frame"):
        evaluate.evaluate(ENV, still, video=Video(str(gif), window_s=(10.0, 11.0)))
    assert not gif.exists()


def test_the_committed_gif_is_what_the_command_beside_it_makes():
    """The README's caption and the scenario's page print one command, and the committed GIF
    has its frames, rate and size (its pixels are the renderer's: not compared here)."""
    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text().splitlines()
    caption = next(line for line in readme[:15] if "push_cart_ramp.gif --video-window" in line)
    command = caption.split("`")[-2]
    page = (root / "docs" / "environments" / "PushCartRamp.md").read_text()
    assert f"```bash\n{command}\n```" in page
    args = build_parser().parse_args(shlex.split(command)[1:])
    film = video.from_options(
        args.video, window=args.video_window, fps=args.video_fps, size=args.video_size
    )
    env = gym.make(args.env)
    steps = film.steps(env.unwrapped.dt, env.unwrapped.episode_steps)
    env.close()
    with Image.open(root / args.video) as gif:
        assert (gif.n_frames, gif.size, gif.info["duration"]) == (
            len(steps),
            film.size_px,
            round(1000 / film.frames_per_s()),
        )
