"""``dfmpc video``: one rendered episode as a GIF, a frame strip, or an MP4 (Gymnasium's RecordVideo).

    dfmpc video --controller random+shield --driver adversarial --out shield.gif
    dfmpc video --controller dfmpc --out dfmpc.mp4          # RecordVideo, needs the [video] extra

Frames come from the environment's ``rgb_array`` renderer (highway-env road and cars, the red
light, the gap bars green/red with their margins); behind the shield a second line shows the
proposed and the applied input, yellow when the shield corrected it.  ``--strip K`` also writes
``<out>.strip.png`` with ``K`` evenly spaced frames stacked (a figure for a paper).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.config import options_with
from ..core.errors import ValidationError
from ..core.files import write_atomic

FORMATS = (".gif", ".mp4", ".png")


def _policy(spec: Any, env: Any, seed: int) -> Any:
    """``obs -> action`` of a controller spec of ``dfmpc evaluate`` (:func:`~dfmpc.agents.specs.build_controller`)."""
    from ..agents.specs import build_controller, env_action

    base = env.unwrapped
    ctrl = build_controller(spec, env)
    ctrl.reset(seed + 17)  # a random policy's draws are not the environment's

    def act(obs: Any) -> np.ndarray:
        return env_action(ctrl.act(*base.state), env)

    return act


@dataclass(frozen=True)
class VideoOptions:
    """How an episode is recorded (``dfmpc video``'s options but the controller, the driver and
    ``--out``): its seed, its length (``steps``, default the scenario's), ``strip`` frames of a
    ``.strip.png`` (0: none) and the GIF's frame rate ``fps``."""

    seed: int = 0
    steps: int | None = None
    strip: int = 0
    scenario: str = "paper"
    fps: float = 4.0


def record_episode(
    controller: str, driver: str, out: Path, options: VideoOptions | None = None, **fields: Any
) -> dict[str, Any]:
    """Run one episode of ``controller`` against ``driver`` with ``rgb_array`` rendering and write it
    to ``out`` (.gif, .mp4 or .png); returns its totals and the files written.  ``options`` (or
    :class:`VideoOptions` fields as keywords) say how."""
    from .evaluate import parse_controller

    opts = options_with(VideoOptions, options, fields)
    spec = parse_controller(controller, "--controller")
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise ValidationError("--out", f"a file ending in one of {list(FORMATS)}", str(out))
    if opts.strip < 0:
        raise ValidationError("--strip", "an integer >= 0", opts.strip)
    from ..core.files import out_dir

    out_dir(out.parent, "--out", overwrite=True)  # the folder may hold other files; the file is checked by the CLI
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
    env = _environment(spec, driver, out, opts)
    frames, totals = _play(env, spec, opts.seed)
    written = []
    if suffix == ".mp4":
        produced = out.parent / f".{out.stem}.video" / f"{out.stem}-episode-0.mp4"
        os.replace(produced, out)
        import shutil

        shutil.rmtree(produced.parent, ignore_errors=True)
        written.append(out)
    elif suffix == ".gif":
        written.append(write_gif(out, frames, opts.fps))
    if opts.strip or suffix == ".png":
        target = out if suffix == ".png" else out.with_name(out.stem + ".strip.png")
        written.append(_write_strip(target, frames, opts.strip or 6))
    totals["frames"] = len(frames)
    totals["files"] = [str(p) for p in written]
    return totals


def _environment(spec: Any, driver: str, out: Path, opts: VideoOptions) -> Any:
    """``dfmpc/Platoon-v0`` rendering ``rgb_array`` frames, behind the shield when ``spec`` asks, and
    for an ``.mp4`` inside RecordVideo (writing into a hidden folder next to ``out``)."""
    import gymnasium as gym

    kwargs: dict[str, Any] = {"scenario": opts.scenario, "driver": driver, "render_mode": "rgb_array"}
    if opts.steps is not None:
        kwargs["episode_steps"] = opts.steps
    from ..agents.specs import shield_env

    env: Any = shield_env(spec, gym.make("dfmpc/Platoon-v0", **kwargs))
    if out.suffix.lower() == ".mp4":
        try:
            import moviepy  # noqa: F401  (RecordVideo's writer)
        except ImportError:
            raise ValidationError(
                "--out", "a .gif or .png (or install the video extra: pip install -e '.[video]')", str(out)
            ) from None
        from gymnasium.wrappers import RecordVideo

        folder = out.parent / f".{out.stem}.video"  # RecordVideo's own folder, then moved to ``out``
        env = RecordVideo(env, str(folder), name_prefix=out.stem, episode_trigger=lambda i: i == 0)
    return env


def _play(env: Any, spec: Any, seed: int) -> tuple[list[Any], dict[str, Any]]:
    """One episode of ``spec``'s controller from ``seed``: every rendered frame, and the steps,
    violating steps and shield corrections; the environment is closed at the end."""
    obs, _ = env.reset(seed=seed)
    act = _policy(spec, env, seed)
    frames = [env.render()]
    done = False
    totals: dict[str, Any] = {"steps": 0, "violations": 0, "interventions": 0}
    while not done:
        obs, _r, terminated, truncated, info = env.step(act(obs))
        frames.append(env.render())
        totals["steps"] += 1
        totals["violations"] += int(info.get("cost", 0.0) > 0)
        totals["interventions"] += int((info.get("shield") or {}).get("intervened", False))
        done = terminated or truncated
    env.close()
    return frames, totals


def write_gif(out: Path, frames: list[Any], fps: float) -> Path:
    """The frames as an endlessly looping GIF at ``fps`` frames per second."""
    from PIL import Image

    images = [Image.fromarray(f) for f in frames if f is not None]
    duration = int(1000 / fps)
    write_atomic(
        out,
        lambda tmp: images[0].save(
            tmp, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0, optimize=True
        ),
    )
    return out


def _write_strip(target: Path, frames: list[Any], k: int) -> Path:
    """``k`` evenly spaced frames stacked top to bottom, as one PNG."""
    from PIL import Image

    idx = np.linspace(0, len(frames) - 1, k).round().astype(int)
    sheet = np.concatenate([frames[i] for i in idx], axis=0)
    write_atomic(target, lambda tmp: Image.fromarray(sheet).save(tmp, format="PNG", optimize=True))
    return target


def video_command(controller: str, driver: str, out: str | Path, overwrite: bool, options: VideoOptions) -> int:
    """``dfmpc video``: refuses an existing ``out`` without ``overwrite``, then :func:`record_episode`;
    prints the episode's totals and the files written."""
    out = Path(out)
    if out.exists() and not overwrite:
        raise ValidationError("--out", "a new file", str(out), "it exists: give --overwrite to replace it")
    t = record_episode(controller, driver, out, options)
    print(
        f"{t['steps']} steps, {t['violations']} violating, {t['interventions']} corrected by the shield -> "
        + ", ".join(t["files"])
    )
    return 0
