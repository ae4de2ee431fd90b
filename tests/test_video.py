"""``dfmpc video``: GIF, frame strip, and Gymnasium's RecordVideo (the [video] extra)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.agents.shield import DFMPCShield
from dfmpc.core.errors import ValidationError
from dfmpc.experiments.video import record_episode
from PIL import Image

from dfmpc.cli import main


def test_gif_and_strip_have_every_frame(tmp_path):
    out = tmp_path / "brake.gif"
    totals = record_episode("brake", "uniform", out, seed=1, steps=4, strip=3)
    assert totals["steps"] == 4 and totals["frames"] == 5
    gif = Image.open(out)
    assert gif.n_frames == 5 and gif.size == (800, 200)
    strip = Image.open(tmp_path / "brake.strip.png")
    assert strip.size == (800, 3 * 200)


def test_shield_note_on_frames():
    env = DFMPCShield(gym.make("dfmpc/Platoon-v0", driver="adversarial", render_mode="rgb_array", episode_steps=3))
    env.reset(seed=2)
    plain = env.render()
    assert env.unwrapped.render_note is None
    _, _, _, _, info = env.step(np.array([-1.0], np.float32))
    text, alert = env.unwrapped.render_note
    assert text.startswith("shield: proposed") and alert == info["shield"]["intervened"]
    noted = env.render()
    assert noted.shape == plain.shape and not np.array_equal(noted[18:34], plain[18:34])  # the second line
    env.reset(seed=2)
    assert env.unwrapped.render_note is None


def test_record_video_mp4(tmp_path):
    pytest.importorskip("moviepy", reason="RecordVideo needs the video extra (pip install -e '.[video]')")
    argv = ["video", "--controller", "random+shield", "--driver", "uniform", "--episode-steps", "3"]
    code = main([*argv, "--format", "mp4", "--out", str(tmp_path)])
    out = tmp_path / "random_shield-uniform-seed0.mp4"  # the file's name says what it shows
    assert code == 0 and out.is_file() and out.stat().st_size > 1000


def test_bad_output_names_the_field(tmp_path):
    with pytest.raises(ValidationError, match="--out"):
        record_episode("brake", "uniform", tmp_path / "clip.avi", steps=2)
    assert main(["video", "--controller", "lqr", "--out", str(tmp_path)]) == 2
